"""Photo page: upload a photo, see the landmarks found, the textured 3D face
beside it; correct the landmarks by uploading a file (download the detected
ones as ``.pts`` to edit them in any landmark tool)."""

from __future__ import annotations

import io

import streamlit as st

from ...photo.landmark_file import pts_text
from ...photo.pipeline import overlay
from .. import state
from ..widgets import face_preview

PHOTO_TYPES = ["jpg", "jpeg", "png", "webp", "bmp", "tif", "tiff", "ppm"]


def page() -> None:
    st.title("Photo")
    st.caption("A 3D face from one photo: 68 landmarks found offline (MediaPipe) or uploaded, the face model "
               "fitted to them (pose, identity, expression), the photo baked into the skin. The neutral face "
               "can then be animated and exported like any other.")
    a, b = st.columns([3, 2])
    upload = a.file_uploader("Photo", type=PHOTO_TYPES, key="ph_upload")
    marks = b.file_uploader("Landmarks (optional, .pts or .json)", type=["pts", "json", "ljson"], key="ph_marks")
    if upload is None:
        st.info("Upload a photo of a face (a portrait works best; the largest, most frontal face is used).")
        return
    which = int(st.session_state.get("ph_face", 0))
    face, result = state.photo_face(upload.getvalue(), upload.name, None if marks is None else marks.getvalue(),
                                    None if marks is None else marks.name, which)
    state.set_current(face)
    found = len(result.faces_found)
    if found > 1:
        st.selectbox("Face in the photo", range(found), key="ph_face",
                     format_func=lambda k: f"face {k}" + (" (largest, most frontal)" if k == 0 else ""))
    g = face.generator
    yaw, pitch, roll = g["yaw_pitch_roll_deg"]
    st.markdown(f"Landmarks: **{g['landmarks']}** · fitted landmarks off by **{g['nme']:.3f}** of the eye "
                f"distance · head turned {yaw:.0f}°, tilted {pitch:.0f}°, rolled {roll:.0f}°")
    left, right = st.columns([2, 3], gap="large")
    with left:
        picture = io.BytesIO()
        overlay(result, 900).save(picture, format="PNG")
        st.image(picture.getvalue(), caption="landmarks: green as found or given, red as fitted", width="stretch")
        st.download_button("Landmarks (.pts)", pts_text(result.fit.landmarks).encode(),
                           file_name=f"{face.name}.pts", mime="text/plain", key="ph_pts", on_click="ignore")
    with right:
        face_preview(face, key="photo", height=520, views=("front", "three_quarter"))
