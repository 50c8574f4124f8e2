"""Photo page: upload a photo, see the landmarks found, drag them where they
belong and fit again, the textured 3D face beside the photo. Landmarks can
also come from a file (download the current ones as ``.pts`` to edit them in
any landmark tool)."""

from __future__ import annotations

import hashlib
import io

import streamlit as st

from ...base.errors import StudioError
from ...formats.landmark_file import pts_text
from ...formats.png import save_png
from ...render.overlay import landmark_overlay
from .. import state
from ..landmark_editor import edited_landmarks, landmark_editor
from ..widgets import face_preview

PHOTO_TYPES = ["jpg", "jpeg", "png", "webp", "bmp", "tif", "tiff", "ppm"]
EDITS = "ph_edits"  #: session key: ((photo digest, face index), .pts bytes) of the user's dragged landmarks
EDITED_NAME = "edited-in-app.pts"


def page() -> None:
    st.title("Photo")
    st.caption("A 3D face from one photo: 68 landmarks found offline (MediaPipe) or uploaded, the face model "
               "fitted to them (pose, identity, expression), the photo baked into the skin. Drag landmarks "
               "that are off, then fit again. The neutral face can be animated and exported like any other.")
    a, b = st.columns([3, 2])
    upload = a.file_uploader("Photo", type=PHOTO_TYPES, key="ph_upload")
    marks = b.file_uploader("Landmarks (optional, .pts or .json)", type=["pts", "json", "ljson"], key="ph_marks")
    if upload is None:
        st.info("Upload a photo of a face (a portrait works best; the largest, most frontal face is used).")
        return
    with st.expander("Second photo: a profile or three-quarter view of the same person (optional)"):
        st.caption("Fitted with the same identity, it pins the face's depth (nose, chin, brow), which one photo "
                   "leaves to the population's statistics. Its landmarks are detected, or upload them: a JSON "
                   "file may give the points the profile does not show as null.")
        c, d = st.columns([3, 2])
        side = c.file_uploader("Profile photo", type=PHOTO_TYPES, key="ph_profile")
        side_marks = d.file_uploader("Profile landmarks (optional)", type=["pts", "json", "ljson"],
                                     key="ph_profile_marks")
    data = upload.getvalue()
    which = int(st.session_state.get("ph_face", 0))
    extra = (None if side is None else side.getvalue(), None if side_marks is None else side_marks.getvalue(),
             None if side_marks is None else side_marks.name)
    here = (hashlib.sha1(data).hexdigest(), which, None if marks is None else hashlib.sha1(marks.getvalue()).hexdigest())
    edits = st.session_state.get(EDITS)
    if edits is not None and edits[0] != here:
        edits = st.session_state[EDITS] = None  # another photo, face or file: the drags were for the old one
    if edits is not None:
        try:
            face, result = state.photo_face(data, upload.name, edits[1], EDITED_NAME, 0, *extra)
        except StudioError as exc:  # dragged until they fit no face (refused): back to the found ones
            st.error(f"{exc} — the dragged landmarks are dropped")
            edits = st.session_state[EDITS] = None
    if edits is None:
        face, result = state.photo_face(data, upload.name, None if marks is None else marks.getvalue(),
                                        None if marks is None else marks.name, which, *extra)
    state.set_current(face)
    found = len(result.faces_found)
    if found > 1 and edits is None:
        st.selectbox("Face in the photo", range(found), key="ph_face",
                     format_func=lambda k: f"face {k}" + (" (largest, most frontal)" if k == 0 else ""))
    g = face.provenance
    yaw, pitch, roll = g.yaw_pitch_roll_deg
    source = "dragged in the app" if edits is not None else g.landmarks
    st.markdown(f"Landmarks: **{source}** · fitted landmarks off by **{g.nme:.3f}** of the eye "
                f"distance · head turned {yaw:.0f}°, tilted {pitch:.0f}°, rolled {roll:.0f}°")
    for doubt in result.warnings:  # a fit kept, but one to check (see generators/photo.py)
        st.warning(doubt)
    if result.profile is not None:
        with st.expander(f"Profile: {g.profile.landmarks} landmarks, head turned "
                         f"{g.profile.yaw_pitch_roll_deg[0]:.0f}°", expanded=False):
            picture = io.BytesIO()
            save_png(landmark_overlay(result, 900, profile=True), picture)
            st.image(picture.getvalue(), caption="profile: green as found or given, red as fitted", width=420)
    left, right = st.columns([2, 3], gap="large")
    with left:
        value = landmark_editor(result.photo.pixels, result.fit.landmarks, result.fit.reprojected, key="ph_editor")
        try:
            got = edited_landmarks(value, result.photo.size)
        except StudioError as exc:
            st.error(str(exc))
            got = None
        if got is not None and got[1] != st.session_state.get("ph_nonce"):
            st.session_state["ph_nonce"] = got[1]
            st.session_state[EDITS] = (here, pts_text(got[0]).encode())
            st.rerun()
        c1, c2 = st.columns(2)
        c1.download_button("Landmarks (.pts)", pts_text(result.fit.landmarks).encode(),
                           file_name=f"{face.name}.pts", mime="text/plain", key="ph_pts", on_click="ignore")
        if edits is not None and c2.button("Back to the found landmarks", key="ph_undo"):
            st.session_state[EDITS] = None
            st.rerun()
    with right:
        face_preview(face, key="photo", height=520, views=("front", "three_quarter"))
