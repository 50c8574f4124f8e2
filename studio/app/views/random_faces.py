"""Random page: a crowd of faces within ±σ of the population, by seed."""

from __future__ import annotations

import streamlit as st

from ...render.pictures import contact_sheet
from .. import state
from ..widgets import face_preview

GRID_SIZES = (4, 9, 16)
THUMB = 192  #: crowd thumbnail size, pixels
MAX_SEED = 2**31 - 1


@st.cache_resource(max_entries=6, show_spinner="Making the crowd…")
def _sheet(seed: int, sigma: float, count: int):
    faces = state.random_crowd(seed, sigma, count)
    columns = 2 if count == 4 else (3 if count == 9 else 4)
    return contact_sheet([f.render("front", THUMB) for f in faces], [f"#{k}" for k in range(count)], columns=columns)


def page() -> None:
    st.title("Random faces")
    st.caption("Faces drawn from the statistical model of real light-stage faces, each PCA coefficient within "
               "±σ standard deviations. The same seed always gives the same crowd.")
    a, b, c = st.columns(3)
    seed = a.number_input("Seed", 0, MAX_SEED, 0, step=1, key="rnd_seed")
    sigma = b.slider("σ limit (standard deviations)", 0.5, 3.0, 2.0, 0.1, key="rnd_sigma",
                     help="How far from the average face each coefficient may go; 3 covers nearly everyone.")
    count = c.selectbox("Crowd", GRID_SIZES, index=1, key="rnd_count", format_func=lambda n: f"{n} faces")
    faces = state.random_crowd(int(seed), float(sigma), int(count))
    grid, detail = st.columns([1, 1], gap="large")
    with grid:
        st.image(_sheet(int(seed), float(sigma), int(count)), width="stretch")
    with detail:
        pick = st.selectbox("Face to look at and export", range(count), key="rnd_pick",
                            format_func=lambda k: f"#{k} — {faces[k].name}, Mahalanobis {faces[k].mahalanobis:.2f}")
        face = faces[min(int(pick), count - 1)]
        state.set_current(face)
        face_preview(face, key="random", height=460)
