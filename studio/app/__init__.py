"""The Streamlit studio app (``face-studio app``).

``main.py`` is the script Streamlit runs; ``views/`` holds one module per
page, listed in ``views/__init__.py`` (not ``pages/``: Streamlit would take
that folder for its older multipage mode); ``state.py`` what pages share;
``widgets.py`` the face preview and charts; ``viewer/`` the offline WebGL
3D view.
"""
