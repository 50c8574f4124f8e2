"""The interactive 3D view: a Streamlit component whose page and WebGL code
live in ``frontend/`` and are served by Streamlit itself (offline, no CDN).

The Python side turns a :class:`~studio.face.Face` into byte arrays
(:func:`mesh_payload`); the browser side (``frontend/viewer.js``) draws them
and keeps its camera when a new mesh arrives.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from ...base.errors import StudioError
from ..components import component

FRONTEND = Path(__file__).parent / "frontend"
_revisions = itertools.count()


def mesh_payload(face, vertices: np.ndarray | None = None) -> dict:
    """The component's arguments for a face.

    Parameters
    ----------
    face : Face
    vertices : (V, 3) float, optional
        A pose of the face (default: its calibrated rest mesh).

    Returns
    -------
    dict
        ``positions``, ``normals`` (float32 bytes), ``colors`` (uint8 sRGB
        bytes), ``triangles`` (uint16 bytes), ``topology``, ``center``,
        ``radius`` (mm) and ``revision``.
    """
    vertices = face.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    a = face.appearance
    triangles, normals, colors = face.context.renderer.surface(vertices, a.skin_color, a.iris_color,
                                                              a.eyebrow_thickness)
    if face.texture is not None:  # a photo face: its texture, sampled at the vertices
        colors = np.rint(np.clip(face._textured_colors, 0, 1) * 255).astype(np.uint8)
    if len(vertices) > np.iinfo(np.uint16).max:
        raise StudioError("the 3D view takes meshes of up to 65535 vertices")
    used = vertices[np.unique(triangles)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    return {
        "positions": vertices.astype(np.float32).tobytes(),
        "normals": normals.tobytes(),
        "colors": colors.tobytes(),
        "triangles": triangles.astype(np.uint16).tobytes(),
        # the triangles depend on the generic topology only
        "topology": f"{len(vertices)}:{len(triangles)}",
        "center": [float(x) for x in (lo + hi) / 2],
        "radius": float(0.5 * np.max(hi - lo)),
        "revision": next(_revisions),
    }


def face_viewer(face, key: str, height: int = 440, vertices: np.ndarray | None = None) -> None:
    """Show a face in the interactive 3D view (call from a Streamlit page)."""
    component("face_viewer", FRONTEND)(key=key, default=None, height=height, **mesh_payload(face, vertices))
