"""Animating a calibrated face: expressions, FAP streams, frames.

A thin layer over :class:`~studio.animation.rig.FaceRig` (the deformation)
and :class:`~studio.animation.faps.FapAnimator` (FAPs to rig states).
"""

from __future__ import annotations

import logging
from typing import Iterator

import numpy as np

from ..base.errors import StudioError
from .track import FapTrack
from .faps import FapAnimator, FapFrame, check_frame, expression_number, viseme_number
from .rig import FaceRig, RigState

log = logging.getLogger(__name__)


class FaceAnimator:
    """Everything that animates one face (built once per face).

    Parameters
    ----------
    rest : (V, 3) float
        The calibrated neutral face.
    """

    def __init__(self, rest: np.ndarray):
        self.rig = FaceRig(rest)
        self.faps = FapAnimator(self.rig)

    def expression_state(self, name: str, intensity: float = 63) -> RigState:
        """The state of one basic expression at an MPEG-4 intensity (0..63)."""
        number, level = check_expression(name, intensity)
        frame = FapFrame.neutral()
        frame.expression = (number, int(round(level)), 0, 0)
        return self.faps.state(frame)

    def expression(self, name: str, intensity: float = 63) -> np.ndarray:
        """(V, 3) vertices of the face showing an expression."""
        return self.rig.deform(self.expression_state(name, intensity))

    def expression_mix(self, mix: np.ndarray) -> np.ndarray:
        """(V, 3) vertices of a muscle-driven mix of the six basic expressions.

        ``mix`` : (6,) float, the fraction of each one's full intensity (MPEG-4
        order, see :func:`~studio.animation.expression_transfer.mix_vector`).
        """
        return self.rig.deform(self.faps.state(FapFrame.neutral(), mix=np.asarray(mix, dtype=np.float64)))

    def viseme(self, viseme, amount: float = 1.0) -> np.ndarray:
        """(V, 3) vertices of a viseme at a fraction (0..1) of its full shape.

        ``viseme`` is its number (1-14) or one of its phonemes ("p", "A:", ...).
        """
        number, level = check_viseme(viseme, amount)
        frame = FapFrame.neutral()
        frame.viseme = (int(number), 0, int(round(63 * level)))
        return self.rig.deform(self.faps.state(frame))

    def states(self, track: FapTrack, warn=None) -> Iterator[RigState]:
        """Rig states of a FAP track, frame by frame (bounded memory).

        Out-of-range low-level values are clamped; each clamp is reported
        once per FAP through ``warn`` (default: the log).
        """
        warn = warn or log.warning
        reported = set()
        for k in range(len(track)):
            frame = FapFrame(track.values[k], tuple(track.visemes[k]), tuple(track.expressions[k]))
            frame, warnings = check_frame(frame, f"frame {k}")
            for w in warnings:
                key = w.split(" = ")[0].split(": ", 1)[1]
                if key not in reported:
                    reported.add(key)
                    warn(w + " (reported once)")
            yield self.faps.state(frame)

    def frames(self, track: FapTrack, warn=None) -> Iterator[np.ndarray]:
        """(V, 3) vertices per frame of a FAP track."""
        for state in self.states(track, warn):
            yield self.rig.deform(state)

    def trajectory_states(self, trajectory) -> Iterator[RigState]:
        """Rig states reproducing a feature-point trajectory (see :mod:`.trajectory`)."""
        from .trajectory import TrajectorySolver

        yield from TrajectorySolver(self.faps, trajectory).states()


def check_expression(name: str, intensity: float = 63) -> tuple[int, float]:
    """An expression's number (1-6) and intensity (0..63), or a StudioError naming
    the bad one (a front end checks them before it loads the face)."""
    return expression_number(name), _level(intensity, "intensity", 63.0, "MPEG-4 expression intensity")


def check_viseme(viseme, amount: float = 1.0) -> tuple[int, float]:
    """A viseme's number (1-14; given as a number or one of its phonemes) and
    amount (0..1), or a StudioError naming the bad one."""
    number = viseme if isinstance(viseme, (int, np.integer)) and 1 <= viseme <= 14 else viseme_number(viseme)
    return int(number), _level(amount, "amount", 1.0, "a fraction of the viseme")


def _level(value, name: str, top: float, meaning: str) -> float:
    """A finite number in 0..top, or a StudioError naming the argument."""
    try:
        level = float(value)
    except (TypeError, ValueError):
        raise StudioError(f"{name} must be a number 0..{top:g}, not {value!r}") from None
    if not np.isfinite(level) or not 0 <= level <= top:
        raise StudioError(f"{name} must be 0..{top:g} ({meaning}), not {value!r}")
    return level
