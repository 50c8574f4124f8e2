"""The app's own Streamlit components (the 3D view, the landmark editor):
pages and scripts served from the package, declared on first use so that
importing the studio does not need Streamlit's runtime."""

from __future__ import annotations

from pathlib import Path

_declared: dict[str, object] = {}


def component(name: str, folder: Path):
    """The Streamlit component ``name`` whose ``index.html`` is in ``folder``."""
    if name not in _declared:
        import streamlit.components.v1 as components

        _declared[name] = components.declare_component(name, path=str(folder))
    return _declared[name]
