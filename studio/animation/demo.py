"""A short demonstration FAP stream (the gallery's clip and a starting point for your own)."""

from __future__ import annotations

import numpy as np

from .track import FapTrack

FPS = 25.0


def demo_track() -> FapTrack:
    """2.4 s at 25 fps: a smile comes in, a blink, four visemes (m, A, t, U) while
    the smile fades, then surprise with a head turn.

    Returns
    -------
    FapTrack
        60 frames; FAP 2 (expression), FAP 1 (viseme) and low-level FAPs 19/20
        (upper lids) and 49 (head yaw, AU).
    """
    n = 60
    t = FapTrack.empty(n, FPS)
    ramp = lambda a, b: np.clip((np.arange(n) - a) / (b - a), 0.0, 1.0)  # noqa: E731
    joy = 63 * ramp(0, 14) * (1 - ramp(34, 44))
    surprise = 63 * ramp(44, 54)
    for k in range(n):
        if surprise[k] > 0:
            t.expressions[k] = (6, int(round(surprise[k])), 1, int(round(joy[k])))
        else:
            t.expressions[k] = (1, int(round(joy[k])), 0, 0)
    # a blink: both upper lids down to the lower ones (1024 IRISD) and back
    for k, v in ((17, 512), (18, 1024), (19, 1024), (20, 512)):
        t.values[k, 19] = t.values[k, 20] = v
    # visemes 1 (p b m), 10 (A), 4 (t d), 14 (U): five frames each, blending into the next
    sequence = (1, 10, 4, 14)
    for j, vis in enumerate(sequence):
        nxt = sequence[j + 1] if j + 1 < len(sequence) else 0
        for i in range(5):
            k = 24 + 5 * j + i
            t.visemes[k] = (vis, nxt, int(round(63 * (1 - i / 5))))
    # the head turns towards the subject's left during the surprise
    t.values[:, 49] = 25000 * np.sin(0.5 * np.pi * ramp(44, 59))
    return t
