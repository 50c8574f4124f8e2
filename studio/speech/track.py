"""A speech clip's FAP track: the mouth from the phonemes (coarticulated
visemes), natural blinks, slight head motion and an optional held expression."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.constants import AU_RADIANS
from ..animation.track import FapTrack
from .coarticulation import closures, mouth_track, segments
from .phonemes import PhonemeTable, load_phoneme_table

#: Blinks while speaking: intervals drawn uniformly in this range (s), each
#: blink closing over CLOSE_S and opening over OPEN_S (a real blink's ~100
#: and ~150 ms); the upper lids take this share of the closure (IRISD: the
#: top and bottom FAPs summing to 1024 close the eye).
SPEECH_BLINK_INTERVAL_S = (2.0, 6.0)
SPEECH_BLINK_CLOSE_S = 0.1
SPEECH_BLINK_OPEN_S = 0.15
SPEECH_BLINK_UPPER_SHARE = 0.8
#: Slight head motion: smooth noise of this SD per axis (pitch, yaw, roll, in
#: degrees), with components slower than this period (s).
SPEECH_HEAD_SD_DEG = (1.2, 1.5, 0.6)
SPEECH_HEAD_PERIOD_S = 1.5

LIDS = (19, 20, 21, 22)  # close_t_l, close_t_r, close_b_l, close_b_r eyelid (IRISD)
HEAD = (48, 49, 50)  # head pitch, yaw, roll (AU)


@dataclass(frozen=True)
class SpeechStyle:
    """What is added to the mouth."""

    blinks: bool = True
    head_motion: bool = True
    expression: tuple[int, int] | None = None  #: (1-6, intensity 0..63) held throughout
    seed: int = 0  #: blinks and head motion are random, repeatably


def frame_count(duration: float, fps: float) -> int:
    """Frames covering ``duration`` seconds: the last starts before the audio ends."""
    return max(int(np.ceil(duration * fps - 1e-9)), 1)


def blink_curve(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(T,) lid closure 0..1 with blinks at random intervals."""
    out = np.zeros(len(times))
    lo, hi = SPEECH_BLINK_INTERVAL_S
    t = rng.uniform(0.3 * lo, lo)
    end = times[-1] if len(times) else 0.0
    while t < end:
        rise = (times - t) / SPEECH_BLINK_CLOSE_S
        fall = 1.0 - (times - t - SPEECH_BLINK_CLOSE_S) / SPEECH_BLINK_OPEN_S
        shape = np.clip(np.minimum(rise, fall), 0.0, 1.0)
        out = np.maximum(out, 0.5 - 0.5 * np.cos(np.pi * shape))  # eased in and out
        t += rng.uniform(lo, hi)
    return out


def head_motion(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(T, 3) head pitch, yaw, roll (rad): smooth noise, zero mean."""
    out = np.zeros((len(times), 3))
    if len(times) < 2:
        return out
    for axis, sd in enumerate(SPEECH_HEAD_SD_DEG):
        # a few sinusoids slower than the period, random phases: smooth and unrepeating
        freqs = rng.uniform(0.15, 1.0, 4) / SPEECH_HEAD_PERIOD_S
        phases = rng.uniform(0, 2 * np.pi, 4)
        amps = rng.uniform(0.5, 1.0, 4)
        wave = (amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * times[None, :] + phases[:, None])).sum(axis=0)
        wave /= np.sqrt(0.5 * (amps ** 2).sum())  # unit SD
        out[:, axis] = np.deg2rad(sd) * wave
    return out


def speech_track(phonemes, sample_rate: int, duration: float, fps: float, visemes: dict[int, np.ndarray],
                 style: SpeechStyle = SpeechStyle(), table: PhonemeTable | None = None,
                 audio: np.ndarray | None = None) -> FapTrack:
    """The FAP track of a speech clip.

    Parameters
    ----------
    phonemes : sequence of tts.Phoneme
    sample_rate : int
    duration : float
        The audio's length (s): the track covers it.
    fps : float
    visemes : dict
        Viseme number -> low-level FAP values (69,) (``faps.load_visemes``).
    style : SpeechStyle
    table : PhonemeTable, optional
        Default: ``generic_face/phonemes.toml``.
    audio : (N,) int16, optional
        The speech (``tts.Speech.audio``): its silences place the lips'
        closures (p, b, m) and the first sound; without it they come from the
        phoneme timing alone.

    Returns
    -------
    FapTrack
        Low-level FAPs only (the visemes are already blended into them), FAP 2
        holding the expression if one is asked for.
    """
    table = table or load_phoneme_table()
    n = frame_count(duration, fps)
    times = np.arange(n) / float(fps)
    track = FapTrack.empty(n, fps)
    segs = segments(phonemes, sample_rate, table)
    holds = closures(segs, table, audio, sample_rate)
    track.values[:] = mouth_track(segs, times, table, visemes, holds) if segs else 0.0
    rng = np.random.default_rng(style.seed)
    if style.blinks:
        closure = blink_curve(times, rng)
        for k, fap in enumerate(LIDS):
            share = SPEECH_BLINK_UPPER_SHARE if k < 2 else 1.0 - SPEECH_BLINK_UPPER_SHARE
            track.values[:, fap] += 1024.0 * share * closure
    if style.head_motion:
        track.values[:, list(HEAD)] += head_motion(times, rng) / AU_RADIANS
    if style.expression is not None:
        number, intensity = style.expression
        track.expressions[:] = (int(number), int(intensity), 0, 0)
    track.name = "face-studio-speech"
    return track
