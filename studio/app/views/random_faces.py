"""Random page: a crowd of faces within ±σ of the population, by seed.

The crowd's pictures are the server's heaviest shared work: every face is
calibrated and rendered on the one GL thread, and a σ change needs a whole new
crowd. So the pictures are kept for every session (a session moving to a σ
another one has seen gets them at once), and the missing ones are made in the
session's turn (:data:`~studio.app.state.render_turns`), not interleaved with
other sessions' renders.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import time

import streamlit as st

from ...face import Face
from ...render.pictures import contact_sheet
from .. import state
from ..widgets import PREVIEW_ANTIALIAS, PREVIEW_SIZE, face_preview

GRID_SIZES = (4, 9, 16)
THUMB = 192  #: crowd thumbnail size, pixels
MAX_SEED = 2**31 - 1
PREVIEW_VIEWS = ("front", "three_quarter")  #: the picked face's rendered pictures
#: Crowd thumbnails the server keeps, by (seed, σ, crowd size, index), about
#: 0.1 MB each: all 26 σ values of one seed's 9-face crowds take 234.
THUMBNAILS_KEPT = 1024
_thumbnails = state.SharedCache(THUMBNAILS_KEPT)
_TICKET = "rnd_turn_ticket"  #: session key: (place in line, when) of a request a newer one replaced
_TICKET_KEPT_S = 30.0  #: how long a replaced request's place is kept for the session's next one

# Calibrates the next face of a crowd while the GL thread renders this one
# (calibration is numpy on the CPU, rendering waits on the GL thread): without
# it the GL thread would idle during every calibration of a session's turn.
_calibrator = ThreadPoolExecutor(max_workers=1, thread_name_prefix="face-studio-crowd")


def _thumbnail_key(face: Face, count: int) -> tuple:
    g = face.provenance
    return (int(g.seed), float(g.sigma), int(count), int(g.index))


def _calibrate(face: Face) -> None:
    face.vertices  # noqa: B018 - computed once and kept by the face


def _crowd_sheet(faces: list[Face], picked: Face, slot):
    """The crowd's contact sheet, making (in this session's turn) the thumbnails
    no session made yet and the picked face's preview pictures; progress goes to
    the placeholder ``slot``."""
    count = len(faces)
    keys = [_thumbnail_key(f, count) for f in faces]
    todo = [k for k, key in enumerate(keys) if key not in _thumbnails]
    if todo:
        check = state.run_check()
        # a request that a newer one replaced (a slider moved on) hands its place in line on
        ticket, since = st.session_state.get(_TICKET, (None, 0.0))
        if ticket is None or time.monotonic() - since > _TICKET_KEPT_S:
            ticket = state.render_turns.ticket()
            st.session_state[_TICKET] = (ticket, time.monotonic())

        def waiting(ahead: int) -> None:
            slot.caption(f"Making the crowd… ({ahead} other crowd{'s' if ahead != 1 else ''} first)")

        with state.render_turns.turn(ticket, check=check, waiting=waiting):
            todo = [k for k in todo if keys[k] not in _thumbnails]  # made while this session waited
            ready = [_calibrator.submit(_calibrate, faces[k]) for k in todo]
            try:
                for done, (k, calibrated) in enumerate(zip(todo, ready)):
                    slot.caption(f"Making the crowd… {count - len(todo) + done} of {count} faces")  # checks too
                    calibrated.result()
                    _thumbnails.setdefault(keys[k], faces[k].render("front", THUMB))
                # every session shows these next: made in the same turn
                for view in PREVIEW_VIEWS:
                    picked.render(view, PREVIEW_SIZE, PREVIEW_ANTIALIAS)
            finally:
                for calibrated in ready:
                    calibrated.cancel()  # a replaced request: leave the rest
        st.session_state.pop(_TICKET, None)
    columns = 2 if count == 4 else (3 if count == 9 else 4)
    thumbs = [_thumbnails.get(key) for key in keys]
    # one dropped from memory since (another session's crowds): rendered again, outside the turn
    thumbs = [f.render("front", THUMB) if t is None else t for t, f in zip(thumbs, faces)]
    return contact_sheet(thumbs, [f"#{k}" for k in range(count)], columns=columns)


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
        slot = st.empty()  # progress, then the sheet
    with detail:
        # before the sheet: its turn renders the picked face's previews too
        pick = st.selectbox("Face to look at and export", range(count), key="rnd_pick",
                            format_func=lambda k: f"#{k} — {faces[k].name}, Mahalanobis {faces[k].mahalanobis:.2f}")
    face = faces[min(int(pick), count - 1)]
    slot.image(_crowd_sheet(faces, face, slot), width="stretch")
    with detail:
        state.set_current(face)
        face_preview(face, key="random", height=460, views=PREVIEW_VIEWS)
