"""The app server's process: its render helper forked first, then Streamlit.

``face-studio app`` (:func:`.launch.app_command`) runs this rather than
``streamlit run``: the helper (:mod:`studio.render.helper`) is forked while
this process still has one thread (forking a threaded server is not safe), so
it imports PyOpenGL and makes its GL context while Streamlit imports and
starts, before any browser asks for a page; the first page's pictures then
find it ready.
"""

from __future__ import annotations

import sys

#: The size the helper prepares a framebuffer for: the Random page's thumbnails come first.
FIRST_PICTURE_SIZE = 192


def main(argv: list[str] | None = None) -> int:
    """Serve ``main.py`` with Streamlit's options ``argv``; Streamlit's exit code."""
    from ..render.helper import allow_helper, start_helper
    from .launch import MAIN, RENDER_HELPER

    allow_helper()
    start_helper(FIRST_PICTURE_SIZE)
    from streamlit.web import cli

    sys.argv = ["streamlit", "run", str(MAIN), *(sys.argv[1:] if argv is None else argv), "--", RENDER_HELPER]
    try:
        cli.main(prog_name="streamlit")
    except SystemExit as exc:  # click ends with it
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0
