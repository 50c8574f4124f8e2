"""Expression page: mix the six basic expressions on the current face, shown
both ways the studio animates a face (the ICT scans' displacements transferred
to it, and its muscle rig driven by the same action units) beside the neutral
face; and the face's 52 ARKit blendshapes, with the blendshape GLB to download."""

from __future__ import annotations

import numpy as np
import streamlit as st

from ...animation.faps import EXPRESSIONS
from ...formats.face_files import blendshape_glb
from ...formats.glb import glb_bytes
from .. import state
from ..widgets import PREVIEW_ANTIALIAS, PREVIEW_SIZE

ARKIT = 52  #: the first 52 blendshapes are ARKit's; then viseme_01..14
STEP = 0.05
#: ARKit shapes by name prefix, in the order the tabs show them
GROUPS = (("Eyes", ("eye",)), ("Jaw", ("jaw",)), ("Mouth", ("mouth",)),
          ("Brows, cheeks, nose", ("brow", "cheek", "nose")), ("Tongue", ("tongue",)))
COLUMNS = 4  #: sliders per row in a group (a left/right pair side by side)
METHODS = (("displacement", "ICT scans transferred (displacement)"), ("muscles", "muscle-driven"))


def _key(name: str) -> str:
    return f"ex_{name}"


def _arkit_key(name: str) -> str:
    return f"ex_ak_{name}"


@st.cache_resource(max_entries=16, show_spinner=False)  # 26,719 × 3 floats each
def _mix(_face, fingerprint: str, weights: tuple, method: str) -> np.ndarray:
    return _face.expression_mix(dict(weights), method)


@st.cache_resource(max_entries=64, show_spinner=False)
def _picture(_face, fingerprint: str, weights: tuple, method: str) -> np.ndarray:
    return _face.render_vertices(_mix(_face, fingerprint, weights, method), "front", PREVIEW_SIZE,
                               antialias=PREVIEW_ANTIALIAS)


@st.cache_resource(max_entries=4, show_spinner="Building the face's blendshapes (once per face)…")  # ~21 MB each
def _blendshapes(_face, fingerprint: str) -> tuple[tuple[str, ...], np.ndarray]:
    names, fields = _face.blendshapes()
    return tuple(names[:ARKIT]), fields[:ARKIT]


@st.cache_resource(max_entries=64, show_spinner=False)
def _arkit_picture(_face, fingerprint: str, weights: tuple) -> np.ndarray:
    return _face.render_vertices(_arkit_vertices(_face, fingerprint, weights), "front", PREVIEW_SIZE,
                               antialias=PREVIEW_ANTIALIAS)


def _arkit_vertices(face, fingerprint: str, weights: tuple) -> np.ndarray:
    """face.vertices + Σ w_k fields[k] over the shapes set (``weights``: (index, w) pairs)."""
    _, fields = _blendshapes(face, fingerprint)
    out = face.vertices.astype(np.float64)
    for k, w in weights:
        out += w * fields[k]
    return out


def _glb(face, vertices: np.ndarray):
    """A deferred download (built on click, off the page's run): the face in this pose."""
    return lambda: glb_bytes(vertices, face.mesh, face.appearance, face.texture)


def _blendshape_glb(face):
    """A deferred download: the face with its 66 blendshapes as morph targets."""
    return lambda: blendshape_glb(face)[0]


def _groups(names: tuple[str, ...]) -> list[tuple[str, list[list[str | None]]]]:
    """Per group, rows of ``COLUMNS`` slider names (None: an empty cell): the
    Left/Right pairs first, side by side, then the single shapes."""
    out = []
    for title, prefixes in GROUPS:
        mine = [n for n in names if n.startswith(prefixes)]
        pairs = [n for n in mine if n.endswith("Left") and n[:-4] + "Right" in mine]
        cells = [c for n in pairs for c in (n, n[:-4] + "Right")]
        cells += [n for n in mine if n not in cells]
        cells += [None] * (-len(cells) % COLUMNS)
        out.append((title, [cells[i:i + COLUMNS] for i in range(0, len(cells), COLUMNS)]))
    return out


def _reset(keys: list[str]) -> None:
    for key in keys:
        st.session_state[key] = 0.0


def page() -> None:
    st.title("Expression")
    st.caption("Mix the six basic expressions on the current face (1 = full intensity), shown both ways the "
               "studio animates a face: the ICT light-stage scans' displacements transferred to it (scaled by "
               "its FAPUs), and its own muscle rig driven by the same action units.")
    face = state.current_face()
    if face is None:
        st.info("No face yet: make one on the Random, Identikit or Photo page, or load an FDP file on the "
                "Export page, then come back here.")
        return
    fingerprint = state.fingerprint(face)
    st.markdown(f"**{face.name}** — {state.describe(face)}")
    cols = st.columns(len(EXPRESSIONS) + 1, vertical_alignment="bottom")
    for col, name in zip(cols, EXPRESSIONS):
        col.slider(name.capitalize(), 0.0, 1.0, 0.0, STEP, key=_key(name))
    cols[-1].button("Neutral", key="ex_reset", on_click=_reset, args=([_key(n) for n in EXPRESSIONS],),
                    help="All six back to 0.")
    weights = tuple((n, round(float(st.session_state[_key(n)]), 4)) for n in EXPRESSIONS)
    said = ", ".join(f"{n} {w:g}" for n, w in weights if w) or "neutral"
    pictures = st.columns(3)
    pictures[0].image(face.render("front", PREVIEW_SIZE, PREVIEW_ANTIALIAS), caption="neutral", width="stretch")
    mixes = {}
    for col, (method, title) in zip(pictures[1:], METHODS):
        col.image(_picture(face, fingerprint, weights, method), caption=f"{title}: {said}", width="stretch")
        mixes[method] = _mix(face, fingerprint, weights, method)
    downloads = st.columns(3)
    for col, (method, _) in zip(downloads, METHODS):
        col.download_button(f"This mix, {method} (GLB)", _glb(face, mixes[method]),
                            file_name=f"{face.name}_{method}.glb", mime="model/gltf-binary", key=f"ex_dl_{method}",
                            on_click="ignore", width="stretch")
    downloads[2].download_button("Blendshapes: 52 ARKit + 14 visemes (GLB)", _blendshape_glb(face),
                                 file_name=f"{face.name}_blendshapes.glb", mime="model/gltf-binary",
                                 key="ex_dl_blendshapes", on_click="ignore", width="stretch",
                                 help="The face with its blendshapes as glTF morph targets (Blender, three.js, "
                                      "Unity); built when you click, a few seconds.")

    arkit = st.expander("ARKit blendshapes", key="ex_arkit", on_change="rerun")
    if not arkit.open:  # built only when opened: the blendshapes take a few seconds per face
        return
    with arkit:
        names, _ = _blendshapes(face, fingerprint)
        st.caption("The face's 52 ARKit blendshapes (the same shapes the GLB carries as morph targets): the "
                   "picture is the neutral face plus each shape's offset times its weight.")
        sliders, picture = st.columns([5, 2], gap="medium")
        with sliders:
            tabs = st.tabs([title for title, _ in GROUPS])
            for tab, (_, rows) in zip(tabs, _groups(names)):
                with tab:
                    for row in rows:
                        for col, name in zip(st.columns(COLUMNS, gap="xsmall"), row):
                            if name is not None:
                                col.slider(name, 0.0, 1.0, 0.0, STEP, key=_arkit_key(name))
        index = {n: k for k, n in enumerate(names)}
        shapes = tuple((index[n], round(float(st.session_state.get(_arkit_key(n), 0.0)), 4)) for n in names
                     if st.session_state.get(_arkit_key(n), 0.0))
        with picture:
            shown = ", ".join(f"{names[k]} {w:g}" for k, w in shapes) or "neutral"
            st.image(_arkit_picture(face, fingerprint, shapes), caption=f"ARKit: {shown}", width="stretch")
            st.button("All to 0", key="ex_ak_reset", on_click=_reset, args=([_arkit_key(n) for n in names],),
                      width="stretch")
            st.download_button("This pose (GLB)", _glb(face, _arkit_vertices(face, fingerprint, shapes)),
                               file_name=f"{face.name}_arkit.glb", mime="model/gltf-binary", key="ex_dl_arkit",
                               on_click="ignore", width="stretch")
