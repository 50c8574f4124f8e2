"""Visemes over time with coarticulation: Cohen & Massaro's dominance model.

Each phoneme segment pulls the mouth towards its viseme's FAP values with a
dominance that peaks at the segment's centre and decays exponentially away
from it, over a time scale that grows with the segment's length. A frame's
low-level FAP values are the dominance-weighted mean of the segments'
targets (pauses target the rest pose), so the mouth glides between visemes
instead of stepping, and a strongly dominant sound (the lips closing on p,
b, m) wins over weaker neighbours. The jaw and the lips blend separately,
each with its own dominances. Closing sounds (p, b, m) are then made to
reach their full shape at their centre and at the frame nearest it: a
closure is all or nothing, and must be seen. Transparent sounds (h) have no target:
their time belongs to the neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .phonemes import IGNORED, TRANSPARENT, PhonemeTable

#: Coarticulation (Cohen & Massaro dominance): a segment's dominance decays
#: exponentially with a time constant of REACH x its length, at least
#: MIN_SCALE (s): neighbours overlap, short sounds still reach their shape.
COARTICULATION_REACH = 0.35
COARTICULATION_MIN_SCALE_S = 0.025
#: Coarticulation is computed over blocks of this many frames, each with the
#: segments whose dominance reaches it: a dominance beyond REACH_SCALES time
#: scales of its centre (below exp(-50) of its peak) is left out.
COARTICULATION_BLOCK_FRAMES = 512
COARTICULATION_REACH_SCALES = 50.0


@dataclass(frozen=True)
class Segment:
    """A phoneme's part in the mouth's motion."""

    viseme: int  #: 0 (rest) or 1-14
    start: float  #: s
    end: float  #: s

    @property
    def centre(self) -> float:
        return 0.5 * (self.start + self.end)


def segments(phonemes, sample_rate: int, table: PhonemeTable) -> list[Segment]:
    """The segments of a phoneme sequence (``tts.Phoneme``), in seconds;
    transparent and ignored phonemes are dropped, diphthongs split in two."""
    out = []
    for p in phonemes:
        start, end = p.start / sample_rate, p.end / sample_rate
        glide = table.glide(p.symbol)
        if glide is not None:  # a diphthong: two halves, two targets
            middle = 0.5 * (start + end)
            out += [Segment(glide[0], start, middle), Segment(glide[1], middle, end)]
            continue
        v = table.viseme(p.symbol)
        if v in (TRANSPARENT, IGNORED):
            continue
        out.append(Segment(v, start, end))
    return out


def dominance(segs: list[Segment], times: np.ndarray, table: PhonemeTable, articulator: str = "lips") -> np.ndarray:
    """(S, T) dominance of each segment at each time, for one articulator.

    D_s(t) = alpha_v exp(-|t - c_s| / tau_s), tau_s = max(REACH * length_s,
    MIN_SCALE): alpha from the table, per viseme and articulator.
    """
    if not segs:
        return np.zeros((0, len(times)))
    c = np.array([s.centre for s in segs])
    tau = np.maximum(COARTICULATION_REACH * np.array([s.end - s.start for s in segs]), COARTICULATION_MIN_SCALE_S)
    alpha = np.array([table.dominance[articulator][s.viseme] for s in segs])
    return alpha[:, None] * np.exp(-np.abs(times[None, :] - c[:, None]) / tau[:, None])


def viseme_weights(segs: list[Segment], times: np.ndarray, table: PhonemeTable, articulator: str = "lips"
                   ) -> np.ndarray:
    """(S, T) each segment's share of one articulator at each time (columns sum to 1)."""
    d = dominance(segs, times, table, articulator)
    total = d.sum(axis=0, keepdims=True)
    return np.divide(d, total, out=np.zeros_like(d), where=total > 0)


def mouth_track(segs: list[Segment], times: np.ndarray, table: PhonemeTable,
                targets: dict[int, np.ndarray]) -> np.ndarray:
    """(T, F) low-level FAP values of the mouth at each time.

    ``targets``: viseme number (1-14) -> its FAP values (F,) by FAP number;
    the rest pose (0) is all zeros. The jaw's FAPs blend with the jaw's
    dominance, the others with the lips'. Works through the times in blocks,
    each with the segments whose dominance reaches it, so time and memory grow
    with the text's length, not its square.
    """
    width = len(next(iter(targets.values())))
    times = np.asarray(times, dtype=np.float64)
    if not segs:
        return np.zeros((len(times), width))
    rows = np.array([targets[s.viseme] if s.viseme else np.zeros(width) for s in segs])
    jaw = list(table.jaw_faps)
    centre = np.array([s.centre for s in segs])
    length = np.array([s.end - s.start for s in segs])
    # beyond REACH_SCALES time scales a dominance is below exp(-50) of its peak:
    # left out of a block's mean (its share there is below 1e-21)
    reach = COARTICULATION_REACH_SCALES * np.maximum(COARTICULATION_REACH * length, COARTICULATION_MIN_SCALE_S)
    out = np.empty((len(times), width))
    for lo in range(0, len(times), COARTICULATION_BLOCK_FRAMES):
        t = times[lo:lo + COARTICULATION_BLOCK_FRAMES]
        near = (centre - reach <= t.max()) & (centre + reach >= t.min())
        if not near.any():  # far from every segment: the nearest one holds the mouth
            near[np.argmin(np.abs(centre - t.mean()))] = True
        sub = [s for s, keep in zip(segs, near) if keep]
        block = viseme_weights(sub, t, table, "lips").T @ rows[near]
        block[:, jaw] = viseme_weights(sub, t, table, "jaw").T @ rows[near][:, jaw]
        out[lo:lo + len(t)] = block
    # closures: the lips must meet on p, b, m whatever the neighbours, and be
    # seen to: over each closing segment the mouth is drawn to its full shape
    # by a raised cosine, all the way at its centre and at the time nearest
    # the centre (a clip's frame rarely falls on the centre itself)
    order = np.argsort(times, kind="stable")
    sorted_times = times[order]
    for s in segs:
        if s.viseme in table.closing:
            half = 0.5 * max(s.end - s.start, 2 * COARTICULATION_MIN_SCALE_S)
            a, b = np.searchsorted(sorted_times, [s.centre - half, s.centre + half])
            k = order[a:b]  # the times the closure touches
            x = np.clip(np.abs(times[k] - s.centre) / half, 0.0, 1.0)
            c = 0.5 + 0.5 * np.cos(np.pi * x)
            if len(k):
                c[np.argmin(np.abs(times[k] - s.centre))] = 1.0
            out[k] = (1.0 - c)[:, None] * out[k] + c[:, None] * targets[s.viseme][None, :]
    return out
