"""The script Streamlit runs for ``face-studio app``: page set-up and menu."""

from __future__ import annotations

import base64
import sys
from pathlib import Path

import streamlit as st


@st.cache_resource(show_spinner=False)
def _render_helper() -> None:
    """Once per server: its pictures are drawn by a helper process on the other
    core, which imports the GL stack and makes its context while this one loads
    the studio (``face-studio app`` asks for it: see studio/app/launch.py)."""
    from studio.render.helper import allow_helper, start_helper

    allow_helper(spawn=True)
    start_helper(192)  # the Random page's thumbnails come first


if "--render-helper" in sys.argv[1:]:
    _render_helper()

from studio.app import state  # noqa: E402 - after the helper started
from studio.app.views import PAGES  # noqa: E402

# a shipped picture (scripts/app_icon.py; a ":material/...:" page icon is fetched from fonts.gstatic.com),
# as a data URL, which Streamlit hands to the browser as it is (given as an image it is a media file of
# each run, and with it the photo page's landmark-upload error did not show: tests/test_app_bad_uploads.py)
_ICON = "data:image/png;base64," + base64.b64encode(Path(__file__).with_name("icon.png").read_bytes()).decode()
st.set_page_config(page_title="Face Studio", page_icon=_ICON, layout="wide")


navigation = st.navigation([st.Page(p.show, title=p.title, url_path=p.url_path, icon=p.icon,
                                    default=(k == 0)) for k, p in enumerate(PAGES)])
navigation.run()
with st.sidebar:  # after the page ran: it may have changed the current face
    face = state.current_face()
    st.caption("Current face: " + (f"**{face.name}** — {state.describe(face)}" if face else "none yet"))
