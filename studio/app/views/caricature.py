"""Caricature page: exaggerate (or soften) the current face's difference from
the mean face, or only its most distinctive or chosen proportions, and see
the face before and after with how distinctive and plausible each is."""

from __future__ import annotations

import numpy as np
import streamlit as st

from ...base.constants import CARICATURE_MAX_FACTOR
from .. import state
from ..widgets import PREVIEW_ANTIALIAS, PREVIEW_SIZE

FACTOR_STEP = 0.05
FACTOR_DEFAULT = 1.5
TOP_DEFAULT = 5
DIFFERENCE = "difference from the mean (all feature points)"
TOP = "most distinctive proportions (top k)"
CHOSEN = "chosen proportions"
MODES = (DIFFERENCE, TOP, CHOSEN)
SOURCE = "car_source"  #: session key: (caricature made current, the face it was made from)


@st.cache_resource(max_entries=32, show_spinner="Making the caricature…")
def _caricature(_face, fingerprint: str, factor: float, top: int | None, proportions: tuple[str, ...] | None):
    """The caricature face and its arithmetic, per (face, settings): shared by sessions (both immutable)."""
    made, c = state.studio().caricature(_face, factor, top=top, proportions=proportions)
    made.vertices  # noqa: B018 - calibrate inside the cache (with its spinner), not on first use
    return made, c


def _make_current(made, source) -> None:
    state.set_current(made)
    st.session_state[SOURCE] = (made, source)
    st.session_state["car_factor"] = 1.0  # the new current face as it is; exaggerate it further from here


def _back(source) -> None:
    state.set_current(source)
    st.session_state[SOURCE] = None


def page() -> None:
    st.title("Caricature")
    st.caption("Exaggerate what makes a face distinctive (factor above 1) or soften it towards the mean face "
               "(below 1; 0 is the mean face itself): either the whole difference from the mean face, or only "
               "its most distinctive or chosen proportions, measured against the population of real faces "
               "(Mena-Chalco et al.). The result is calibrated like any face; where strong exaggeration would "
               "fold the skin, the feature points give way.")
    face = state.current_face()
    if face is None:
        st.info("No face yet: make one on the Random, Identikit or Photo page, or load an FDP file on the "
                "Export page, then come back here.")
        return
    s = state.studio()
    stats = s.proportion_stats
    names, labels = stats.proportions.names, stats.proportions.labels
    label_of = dict(zip(names, labels))
    st.markdown(f"**{face.name}** — {state.describe(face)} · Mahalanobis distance {face.mahalanobis:.2f}")
    undo = st.session_state.get(SOURCE)
    if undo is not None and undo[0] is face:
        st.success(f"The caricature is now the current face (the Export page saves it). It is shown here at "
                   f"factor 1; exaggerate it further, or go back to {undo[1].name}.")
        st.button(f"Back to {undo[1].name}", key="car_back", on_click=_back, args=(undo[1],))

    summary = st.container()  # filled once the caricature is made: distinctiveness, plausibility, folds
    controls, pictures = st.columns([2, 3], gap="large")
    with controls:
        factor = st.slider("Factor", 0.0, float(CARICATURE_MAX_FACTOR), FACTOR_DEFAULT, FACTOR_STEP, key="car_factor",
                           help="1 is the face itself; above 1 a caricature, below 1 an anti-caricature "
                                "(0: the mean face).")
        mode = st.radio("Exaggerate", MODES, key="car_mode")
        a, b = st.columns([1, 3])
        top = a.number_input("k", 1, len(names), min(TOP_DEFAULT, len(names)), 1, key="car_top",
                             disabled=mode != TOP, help="How many of the face's most distinctive proportions.")
        chosen = b.multiselect("Proportions", names, key="car_chosen", format_func=label_of.get,
                               disabled=mode != CHOSEN, placeholder="Choose proportions to exaggerate")
    factor = round(float(factor), 4)
    made = c = None
    if mode == CHOSEN and not chosen:
        controls.warning("Choose one or more proportions to exaggerate (or another mode).")
    else:
        made, c = _caricature(face, state.fingerprint(face), factor, int(top) if mode == TOP else None,
                              tuple(chosen) if mode == CHOSEN else None)
        controls.button("Make the caricature the current face", key="car_use", type="primary",
                        on_click=_make_current, args=(made, face), disabled=c.factor == 1.0,
                        help="Then the Export page saves it and the Expression page animates it.")
    z = stats.z(face.fdps) if c is None else c.z_before
    if c is not None:
        with summary:
            m1, m2, m3, m4 = st.columns(4)
            m1.metric("Distinctiveness (SD)", f"{np.linalg.norm(c.z_before):.2f} → {c.distinctiveness:.2f}",
                      help="Length of the face's proportions vector, in population standard deviations.")
            a = state.studio().caricature_achieved(face, made, c.factor)
            m2.metric("Mahalanobis distance", f"{a.mahalanobis_source:.2f} → {a.mahalanobis_made:.2f}",
                      delta=f"×{a.growth:.2f} (asked ×{c.factor:g})", delta_color="off",
                      help="Distance from the mean face in the feature-point model (how unusual the face is), "
                           "measured on the calibrated heads. It grows a little less than the factor: the "
                           f"pupils, teeth and tongue move rigidly. The caricature's head is "
                           f"{a.median_error_mm:.2f} mm (median) and {a.max_error_mm:.2f} mm (max, "
                           f"{a.worst_point}) from its feature-point file.")
            m3.metric("Flipped triangles", f"{made.calibration.folds_left}",
                      help="Triangles of the calibrated mesh turned inside out (0: a clean mesh).")
            m4.metric("Skin inside eyes or teeth", f"{made.calibration.penetration_mm:.2f} mm",
                      help="Deepest skin left inside a rigid part after the calibration pushed it out (0: none).")
    with pictures:
        left, right = st.columns(2)
        left.image(face.render("front", PREVIEW_SIZE, PREVIEW_ANTIALIAS), caption=f"before: {face.name}",
                   width="stretch")
        if made is not None:
            how = "difference from the mean" if c.mode == "difference" else f"{len(c.selected)} proportion(s)"
            right.image(made.render("front", PREVIEW_SIZE, PREVIEW_ANTIALIAS),
                        caption=f"after: ×{c.factor:g}, {how}", width="stretch")
    order = np.argsort(-np.abs(z), kind="stable")
    table = {"proportion": [labels[k] for k in order], "name": [names[k] for k in order],
             "z (SD)": [round(float(z[k]), 2) for k in order]}
    if c is not None:
        picked = set(c.selected)
        table["after (SD)"] = [round(float(c.z_after[k]), 2) for k in order]
        table["exaggerated"] = [names[k] in picked for k in order]
    st.markdown("**The face's proportions** in population standard deviations (z), most distinctive first")
    st.dataframe(table, hide_index=True, width="stretch", height=38 + 35 * len(names),
                 column_config={"z (SD)": st.column_config.NumberColumn(format="%+.2f"),
                                "after (SD)": st.column_config.NumberColumn(format="%+.2f")})
