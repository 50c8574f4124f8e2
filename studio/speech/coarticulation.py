"""Visemes over time with coarticulation: Cohen & Massaro's dominance model.

Each phoneme segment pulls the mouth towards its viseme's FAP values with a
dominance that peaks at the segment's centre and decays exponentially away
from it, over a time scale that grows with the segment's length. A frame's
low-level FAP values are the dominance-weighted mean of the segments'
targets (pauses target the rest pose), so the mouth glides between visemes
instead of stepping, and a strongly dominant sound (the lips closing on p,
b, m) wins over weaker neighbours. The jaw and the lips blend separately,
each with its own dominances. Transparent sounds (h) have no target:
their time belongs to the neighbours.

Closures (p, b, m) are then imposed over the time the lips are really shut,
whatever the dominances: a closure is all or nothing, and must be seen.
espeak-ng's segment of a stop is mostly its release: the lips' closure is
the audible silence before it (40-55 ms of digital silence before a
voiceless p; a b's voice bar fills the first half of its own segment), and
an m's lips are shut over its whole nasal murmur. So a closure is held from
the start of the quiet stretch that ends at the segment's start (read from
the audio; without it, a fixed lead for voiceless stops) to the segment's
centre (a stop: the burst) or its end (a nasal), eased in and out with
raised cosines that stop short of the neighbours' centres. Before the first
sound the mouth is at rest.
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

#: Closures from the audio: RMS over windows of WINDOW_S (a fifth of a 30 fps
#: frame, fine enough for the silence's edges); a window is quiet below QUIET
#: x the clip's loudest window (espeak-ng's closures are digital silence,
#: a b's voice bar is ~10 % of the peak; at 5 % a vowel's fading last
#: milliseconds, -26 dB, count as the closure too, as a listener hears them).
#: A quiet stretch counts at most MAX_S before the segment
#: (a pause before a phrase-initial p is rest, then a closure).
CLOSURE_WINDOW_S = 0.0025
CLOSURE_QUIET = 0.05
CLOSURE_MAX_S = 0.15
#: Without the audio: the closure of a voiceless stop starts this long before
#: its segment (espeak-ng 1.51, en-us, 175 wpm: 35-70 ms of silence, 45 typical).
CLOSURE_LEAD_S = 0.045
#: The lips move into and out of a closure over at most RAMP_S (about a 30 fps
#: frame and a half: fast enough that the frame before the silence is
#: already mostly closed), never reaching past a neighbour's centre, and at
#: least MIN_RAMP_S.
CLOSURE_RAMP_S = 0.05
CLOSURE_MIN_RAMP_S = 0.01
#: The time nearest a closure's centre shows its full shape if it is at most
#: this far from it (half a 30 fps frame: a short closure, such as a b's
#: voice bar, is seen in a clip even when no frame falls inside it; farther
#: times belong to the neighbours).
CLOSURE_SNAP_S = 0.5 / 30
#: Before the first sound the mouth rests: it starts to move at most
#: LEAD_IN_S before the sound (anticipation) and takes at least MIN_LEAD_IN_S
#: (so frame 0 is at rest even when the audio starts at once).
REST_LEAD_IN_S = 0.1
REST_MIN_LEAD_IN_S = 0.05


@dataclass(frozen=True)
class Segment:
    """A phoneme's part in the mouth's motion."""

    viseme: int  #: 0 (rest) or 1-14
    start: float  #: s
    end: float  #: s
    symbol: str = ""  #: espeak-ng's phoneme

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
            out += [Segment(glide[0], start, middle, p.symbol), Segment(glide[1], middle, end, p.symbol)]
            continue
        v = table.viseme(p.symbol)
        if v in (TRANSPARENT, IGNORED):
            continue
        out.append(Segment(v, start, end, p.symbol))
    return out


@dataclass(frozen=True)
class Closure:
    """A span over which the mouth holds one viseme's full shape (or rest)."""

    viseme: int  #: 0 (rest) or 1-14
    start: float  #: s, fully there from here...
    end: float  #: ...to here
    ramp_in: float  #: s, eased in over this before ``start``
    ramp_out: float  #: s, eased out over this after ``end``
    centre: float | None = None  #: a time whose nearest frame must show the full shape

    def weight(self, times: np.ndarray, ease_in: bool = True) -> np.ndarray:
        """(T,) 0..1: how far the mouth is drawn to the closure at each time
        (``ease_in=False``: 1 from ``start`` to ``end``, 0 elsewhere)."""
        t = np.asarray(times, dtype=np.float64)
        if not ease_in:  # held from start to end only
            return ((t >= self.start) & (t <= self.end)).astype(np.float64)
        into = np.clip((t - (self.start - self.ramp_in)) / self.ramp_in, 0.0, 1.0)
        out_of = np.clip((self.end + self.ramp_out - t) / self.ramp_out, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * np.minimum(into, out_of))


def _quiet_before(audio: np.ndarray, sample_rate: int, at: float, quiet: float) -> float:
    """Seconds of quiet audio (windows of CLOSURE_WINDOW_S below ``quiet``) ending at ``at``."""
    win = max(int(round(CLOSURE_WINDOW_S * sample_rate)), 1)
    end = min(int(round(at * sample_rate)), len(audio))
    n = min(end, int(CLOSURE_MAX_S * sample_rate)) // win
    if n <= 0:
        return 0.0
    chunk = audio[end - n * win:end].astype(np.float64).reshape(n, win)
    loud = np.sqrt((chunk ** 2).mean(axis=1)) >= quiet
    return (n if not loud.any() else n - 1 - int(np.flatnonzero(loud)[-1])) * win / sample_rate


def _window_rms(audio: np.ndarray, sample_rate: int) -> tuple[np.ndarray, int]:
    """RMS of the clip's successive windows of CLOSURE_WINDOW_S, and the window's length in samples."""
    win = max(int(round(CLOSURE_WINDOW_S * sample_rate)), 1)
    n = len(audio) // win
    return np.sqrt((audio[:n * win].astype(np.float64).reshape(n, win) ** 2).mean(axis=1)), win


def closures(segs: list[Segment], table: PhonemeTable, audio: np.ndarray | None = None,
             sample_rate: int | None = None) -> list[Closure]:
    """The spans the mouth must hold: rest before the first sound, and each
    closing segment's (p, b, m) closure.

    Parameters
    ----------
    segs : list of Segment
    table : PhonemeTable
        ``closing`` names the closing visemes, ``closing_to_end`` the sounds
        (nasals) whose lips stay shut to their segment's end,
        ``voiceless_closing`` those whose closure precedes their segment when
        the audio is not given.
    audio : (N,) int16, optional
        The speech; its quiet stretches place the closures and the first sound.
    sample_rate : int, optional
        Of ``audio``.

    Returns
    -------
    list of Closure
        In time order, the rest first.
    """
    out: list[Closure] = []
    if not segs:
        return out
    have_audio = audio is not None and sample_rate and len(audio)
    quiet = 0.0
    # the first sound: the audio's first loud window, or the first non-pause segment
    voiced = [s for s in segs if s.viseme]
    onset = voiced[0].start if voiced else segs[0].start
    if have_audio:
        rms, win = _window_rms(audio, sample_rate)
        # a window is quiet below CLOSURE_QUIET x the clip's loudest
        quiet = CLOSURE_QUIET * float(rms.max()) if len(rms) else 0.0
        loud = np.flatnonzero(rms >= quiet)
        if len(loud):
            onset = loud[0] * win / sample_rate
    lead_from = max(onset - REST_LEAD_IN_S, 0.0)
    out.append(Closure(0, -np.inf, lead_from, 1.0, max(onset - lead_from, REST_MIN_LEAD_IN_S)))
    centres = [s.centre for s in segs]
    for k, s in enumerate(segs):
        if s.viseme not in table.closing:
            continue
        if have_audio:
            start = s.start - _quiet_before(audio, sample_rate, s.start, quiet)
        elif any(s.symbol.startswith(p) for p in table.voiceless_closing):
            start = s.start - CLOSURE_LEAD_S
        else:
            start = s.start
        if start < CLOSURE_WINDOW_S:  # quiet from the clip's first window: closed from its start
            start = min(start, 0.0)
        if k and segs[k - 1].viseme not in table.closing:
            # the closure never reaches back over an open neighbour's centre
            # (a closing one, e.g. the v of "of peppers", gives way to it)
            start = max(start, min(centres[k - 1] + CLOSURE_MIN_RAMP_S, s.start))
        to_end = any(s.symbol.startswith(p) for p in table.closing_to_end)
        end = s.end if to_end else s.centre
        before = max(start - centres[k - 1], 0.0) if k else CLOSURE_RAMP_S
        after = centres[k + 1] - end if k + 1 < len(segs) else CLOSURE_RAMP_S
        out.append(Closure(s.viseme, start, end, float(np.clip(before, CLOSURE_MIN_RAMP_S, CLOSURE_RAMP_S)),
                           float(np.clip(after, CLOSURE_MIN_RAMP_S, CLOSURE_RAMP_S)), s.centre))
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
                targets: dict[int, np.ndarray], holds: list[Closure] | None = None) -> np.ndarray:
    """(T, F) low-level FAP values of the mouth at each time.

    Parameters
    ----------
    segs : list of Segment
    times : (T,) float
        s.
    table : PhonemeTable
    targets : dict
        Viseme number (1-14) -> its FAP values (F,) by FAP number; the rest
        pose (0) is all zeros.
    holds : list of Closure, optional
        The closures to impose (:func:`closures`); default: those of the
        segments alone, without the audio.

    Returns
    -------
    (T, F) float

    The jaw's FAPs blend with the jaw's dominance, the others with the lips'.
    Works through the times in blocks, each with the segments whose dominance
    reaches it, so time and memory grow with the text's length, not its
    square; then the closures are imposed.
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
    # closures (and rest before the first sound): the lips must meet on p, b,
    # m whatever the neighbours, over the time they are really shut, and be
    # seen to: the full shape also at the time nearest a closure's centre, if
    # within CLOSURE_SNAP_S (a clip's frame rarely falls on the centre itself)
    order = np.argsort(times, kind="stable")
    sorted_times = times[order]
    rest = np.zeros(width)
    for c in closures(segs, table) if holds is None else holds:
        lo = -np.inf if not np.isfinite(c.start) else c.start - c.ramp_in
        a, b = np.searchsorted(sorted_times, [lo, c.end + c.ramp_out])
        k = order[a:b]  # the times the closure touches
        if not len(k):
            continue
        w = c.weight(times[k])
        # the jaw is not eased: it follows its dominances up to the closure
        # and from its end, and is held in between; easing it too would shut
        # the jaw of a short open vowel next to a closure (the lips make the
        # contact; a 30 fps frame just outside the silence still shows the
        # vowel's jaw, bench_speech's "jaw at open vowels' nearest frames")
        w_jaw = c.weight(times[k], ease_in=False)
        if c.centre is not None:
            near = np.argmin(np.abs(times[k] - c.centre))
            if abs(times[k][near] - c.centre) <= CLOSURE_SNAP_S:
                w[near] = w_jaw[near] = 1.0
        target = targets[c.viseme] if c.viseme else rest
        w_all = np.repeat(w[:, None], width, axis=1)
        w_all[:, jaw] = w_jaw[:, None]
        out[k] = (1.0 - w_all) * out[k] + w_all * target[None, :]
    return out
