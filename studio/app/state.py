"""What the app's pages share: one :class:`~studio.studio.Studio` per server
process, the current face of each browser session, and cached results.

Rendering always goes through the studio's renderer, which owns one worker
thread (see ``studio/render/renderer.py``): Streamlit runs every session and
rerun in a thread of its own, and an OpenGL context must stay on one thread.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass

import streamlit as st

from ..face import Face
from ..io.fdp_file import fdp_bytes, parse_fdp_bytes
from ..io.mesh_export import glb_bytes, obj_files, ply_bytes
from ..render.materials import Appearance
from ..studio import Studio

#: the session key of the face the Export page writes
CURRENT = "current_face"


@st.cache_resource(show_spinner="Loading the face population (once per server)…")
def studio() -> Studio:
    """The server's studio, with the identikit statistics built."""
    s = Studio()
    s.identikit_space  # noqa: B018 - build the statistics before the first request
    return s


@st.cache_resource(max_entries=64, show_spinner=False)  # ~1.5 MB per face
def identikit_face(positions: tuple, categories: tuple, appearance: Appearance) -> Face:
    """An identikit face for a request (shared by sessions; a face is immutable)."""
    return studio().identikit(positions=dict(positions), categories=dict(categories), appearance=appearance)


@st.cache_resource(max_entries=6, show_spinner=False)  # up to 16 faces each
def random_crowd(seed: int, sigma: float, count: int) -> list[Face]:
    return studio().random_faces(count, seed=seed, sigma=sigma)


@st.cache_resource(max_entries=8, show_spinner="Finding the face and fitting it…")
def photo_face(data: bytes, name: str, landmarks: bytes | None, landmarks_name: str | None, face: int,
               profile: bytes | None = None, profile_landmarks: bytes | None = None,
               profile_landmarks_name: str | None = None):
    """A face from uploaded bytes (cached by their content: a rerun does not refit)."""
    return studio().photo(data, landmarks=landmarks, face=None if landmarks is not None else face,
                          name="".join(c for c in name.split(".")[0] if c.isalnum() or c in "-_") or "photo",
                          landmarks_name=landmarks_name, profile=profile, profile_landmarks=profile_landmarks,
                          profile_landmarks_name=profile_landmarks_name)


def current_face() -> Face | None:
    return st.session_state.get(CURRENT)


def set_current(face: Face) -> None:
    st.session_state[CURRENT] = face


def fingerprint(face: Face) -> str:
    """What a face's mesh, pictures and files depend on, as a cache key (Streamlit
    does not hash a face object: cached functions take it as ``_face`` beside this)."""
    h = hashlib.sha256(face.fdps.tobytes())
    h.update(repr((face.appearance, sorted(map(str, face.generator.items())))).encode())
    if face.texture is not None:
        h.update(face.texture.tobytes())
    return h.hexdigest()


def describe(face: Face) -> str:
    """One line on where a face came from."""
    g = face.generator
    kind = g.get("name", "face")
    if kind == "random":
        return f"random face {g.get('index')} of seed {g.get('seed')} (±{g.get('sigma'):g} SD)"
    if kind == "photo":
        return f"photo face from {g.get('photo')} ({g.get('landmarks')} landmarks)"
    if kind == "caricature":
        how = "difference from the mean" if g.get("mode") == "difference" else "proportions"
        return f"caricature ×{g.get('factor'):g} ({how}) of {g.get('source', {}).get('name')}"
    if kind == "identikit":
        n = len(g.get("requests", {}).get("values", {})) + len(g.get("requests", {}).get("categories", {}))
        unmet = len(g.get("unmet", []))
        return f"identikit face from {n} request(s)" + (f", {unmet} unmet" if unmet else "")
    return f"{kind} face"


@dataclass(frozen=True)
class Downloads:
    """A face's files, as bytes, for the Export page."""

    fdp: bytes
    obj_zip: bytes
    glb: bytes
    ply: bytes
    png: bytes


def downloads(face: Face, name: str) -> Downloads:
    """The face's FDP file, OBJ+MTL (zipped, with the skin texture of a photo face), GLB, PLY
    and PNG picture."""
    mesh = face.studio.mesh
    fdp = fdp_bytes(face.fdps, face.generator, face.measures, face.appearance)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for file_name, data in obj_files(name, face.vertices, mesh, face.appearance, face.texture).items():
            z.writestr(file_name, data)
    png = io.BytesIO()
    face.panel(512).save(png, format="PNG")
    return Downloads(fdp, buf.getvalue(), glb_bytes(face.vertices, mesh, face.appearance, face.texture),
                     ply_bytes(face.vertices, mesh, face.appearance), png.getvalue())


def face_from_upload(data: bytes, file_name: str) -> Face:
    """A face from an uploaded FDP file; StudioError names what is wrong."""
    parsed = parse_fdp_bytes(data, where=file_name)
    stem = "".join(c for c in file_name.split(".")[0] if c.isalnum() or c in "-_")[:64] or "face"
    return studio().face_from_fdps(parsed.points, parsed.generator, name=stem, appearance=parsed.appearance)
