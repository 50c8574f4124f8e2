"""Pieces the pages share: the face preview (rendered picture beside the
interactive 3D view) and the population chart of the identikit measures."""

from __future__ import annotations

import numpy as np
import streamlit as st

from ..face import Face
from .viewer import face_viewer

#: pixel size of the live preview pictures
PREVIEW_SIZE = 384
#: live previews skip multisampling: half the render time on Mesa's software
#: rasteriser (a slider change stays quick), slightly jagged silhouettes; the
#: Export page's PNG is antialiased
PREVIEW_ANTIALIAS = False


def face_preview(face: Face, key: str, height: int = 520, views: tuple[str, ...] = ("front", "three_quarter")) -> None:
    """The interactive 3D view (``height`` CSS pixels) beside rendered pictures of ``views``."""
    view, pictures = st.columns([3, 2])
    # Pictures first: Streamlit sends each element as soon as it is made, so
    # the rendered picture reaches the browser before the 3D view's mesh.
    with pictures:
        for name in views:
            st.image(face.render(name, PREVIEW_SIZE, PREVIEW_ANTIALIAS), caption=f"{name.replace('_', '-')} (rendered)",
                     width="stretch")
    with view:
        face_viewer(face, key=f"{key}_viewer", height=height)


def population_chart(rows: list[dict]):
    """Each measure against the population: where the face lies in the range.

    Parameters
    ----------
    rows : list of dict
        Per measure: ``label``, ``at`` (0..100 % of the population's
        range), ``p5``, ``p25``, ``p50``, ``p75``, ``p95`` (positions of
        those percentiles), ``value`` (text), ``percentile``, ``set`` (bool).
    """
    # (altair and pandas: a second's import, for the Identikit page's chart only)
    import altair as alt
    import pandas as pd

    data = pd.DataFrame(rows)
    data["source"] = np.where(data["set"], "set by you", "follows")
    order = list(data["label"])
    y = alt.Y("label:N", sort=order, title=None, axis=alt.Axis(labelOverlap=False))
    x_scale = alt.Scale(domain=[0, 100])
    whisker = alt.Chart(data).mark_rule(color="#bbb").encode(
        y=y, x=alt.X("p5:Q", scale=x_scale, title="% of the population's range (0 = smallest face, 100 = largest)"),
        x2="p95:Q")
    box = alt.Chart(data).mark_bar(color="#ddd", height=10).encode(
        y=y, x=alt.X("p25:Q", scale=x_scale), x2="p75:Q")
    median = alt.Chart(data).mark_tick(color="#888", thickness=2, size=12).encode(
        y=y, x=alt.X("p50:Q", scale=x_scale))
    face = alt.Chart(data).mark_circle(size=80, opacity=1).encode(
        y=y, x=alt.X("at:Q", scale=x_scale),
        color=alt.Color("source:N", scale=alt.Scale(domain=["set by you", "follows"], range=["#c0392b", "#2e6fa7"]),
                        legend=alt.Legend(title=None, orient="bottom")),
        tooltip=["label", "value", alt.Tooltip("percentile:Q", format=".0f", title="percentile")])
    return (whisker + box + median + face).resolve_scale(x="shared").properties(height=24 * len(data) + 40)
