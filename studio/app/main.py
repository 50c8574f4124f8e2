"""The script Streamlit runs for ``face-studio app``: page set-up and menu."""

from __future__ import annotations

import streamlit as st

from studio.app import state
from studio.app.views import PAGES

st.set_page_config(page_title="Face Studio", page_icon=":material/face:", layout="wide")


navigation = st.navigation([st.Page(p.show, title=p.title, url_path=p.url_path, icon=p.icon,
                                    default=(k == 0)) for k, p in enumerate(PAGES)])
navigation.run()
with st.sidebar:  # after the page ran: it may have changed the current face
    face = state.current_face()
    st.caption("Current face: " + (f"**{face.name}** — {state.describe(face)}" if face else "none yet"))
