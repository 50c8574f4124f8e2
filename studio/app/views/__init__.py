"""The app's pages, in menu order. A new page is a module here with a
``page()`` function, and one line in :data:`PAGES`."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from . import caricature, export, expression, identikit, photo, random_faces, speech


@dataclass(frozen=True)
class PageSpec:
    title: str
    url_path: str  #: the page's address: http://host:port/<url_path> (the first page: /)
    icon: str
    run: Callable[[], None]

    def show(self) -> None:
        """Run the page; a user's bad input becomes a message on it, never a traceback."""
        import streamlit as st

        from ...base.errors import StudioError

        try:
            self.run()
        except StudioError as exc:
            st.error(str(exc))
        except Exception as exc:  # a bug, not the user's input: in full in the server's log, one line here
            logging.getLogger(__name__).exception("the %s page failed", self.title)
            st.error(f"Something went wrong on this page ({type(exc).__name__}); the server's log has the "
                     f"details. The other pages and your current face are unaffected.")


PAGES: tuple[PageSpec, ...] = (
    PageSpec("Random", "random", ":material/casino:", random_faces.page),
    PageSpec("Identikit", "identikit", ":material/tune:", identikit.page),
    PageSpec("Photo", "photo", ":material/photo_camera:", photo.page),
    PageSpec("Caricature", "caricature", ":material/draw:", caricature.page),
    PageSpec("Expression", "expression", ":material/mood:", expression.page),
    PageSpec("Speech", "speech", ":material/record_voice_over:", speech.page),
    PageSpec("Export", "export", ":material/download:", export.page),
)
