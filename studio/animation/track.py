"""A FAP stream in memory: every frame's low-level values, visemes and expressions,
and the limits any stream of the studio keeps to."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

N_FAPS = 68
#: Frame rates outside this range are not animation (and below one frame a
#: second a GIF's delays and a GLB's timestamps stop making sense).
MIN_FPS, MAX_FPS = 1.0, 1000.0
#: Most frames in one stream: an hour at 30 fps. The track holds about 0.7 kB
#: a frame and a clip's rig states about 1 kB (a million frames took 2 GB).
MAX_FRAMES = 108_000


@dataclass
class FapTrack:
    """A FAP stream, every frame fully resolved (held values filled in).

    Attributes
    ----------
    fps : float
    frames : list of (values (69,), viseme (3,), expression (4,))
        Low-level values by FAP number (3..68 used); viseme select1,
        select2, blend; expression select1, intensity1, select2, intensity2.
    """

    fps: float
    values: np.ndarray  #: (n, 69) low-level values by FAP number
    visemes: np.ndarray  #: (n, 3) int
    expressions: np.ndarray  #: (n, 4) int
    name: str = "face-studio"
    version: str = "2.1"
    masks: np.ndarray | None = field(default=None, repr=False)  #: (n, 68) bool, as read

    def __len__(self) -> int:
        return len(self.values)

    @classmethod
    def empty(cls, n: int, fps: float) -> "FapTrack":
        return cls(fps=float(fps), values=np.zeros((n, N_FAPS + 1)), visemes=np.zeros((n, 3), dtype=int),
                   expressions=np.zeros((n, 4), dtype=int))
