"""MPEG-4 facial animation parameter units (FAPUs) of a face.

From the neutral face's feature points (ISO/IEC 14496-2):
IRISD0 = 3.1.y - 3.3.y, ES0 = 3.5.x - 3.6.x, ENS0 = 3.5.y - 9.15.y,
MNS0 = 9.15.y - 2.2.y, MW0 = 8.3.x - 8.4.x; each FAPU is its distance / 1024,
and the angle unit AU is 1e-5 rad. The coordinates are those of the face's
own frame (+x the subject's left, +y up).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..base.constants import AU_RADIANS, FAPU_DIVISOR
from ..base.errors import StudioError
from .feature_points import FeaturePointSet, load_feature_points

_DEFINITIONS = {
    "IRISD0": ("3.1", "3.3", 1),
    "ES0": ("3.5", "3.6", 0),
    "ENS0": ("3.5", "9.15", 1),
    "MNS0": ("9.15", "2.2", 1),
    "MW0": ("8.3", "8.4", 0),
}


@dataclass(frozen=True)
class FAPU:
    """The five FAPU distances of a neutral face, in millimetres."""

    IRISD0: float
    ES0: float
    ENS0: float
    MNS0: float
    MW0: float

    @property
    def units(self) -> dict[str, float]:
        """One FAPU each: the distances / 1024 (mm) and AU (radians)."""
        return {"IRISD": self.IRISD0 / FAPU_DIVISOR, "ES": self.ES0 / FAPU_DIVISOR,
                "ENS": self.ENS0 / FAPU_DIVISOR, "MNS": self.MNS0 / FAPU_DIVISOR,
                "MW": self.MW0 / FAPU_DIVISOR, "AU": AU_RADIANS}

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def compute_fapu(points: np.ndarray, fdps: FeaturePointSet | None = None) -> FAPU:
    """FAPUs of a face from its 84 feature points.

    Parameters
    ----------
    points : (84, 3) float
        Neutral-face feature points (mm).

    Raises
    ------
    StudioError
        If a distance is not positive (the face is not a plausible neutral face).
    """
    fdps = fdps or load_feature_points()
    p = np.asarray(points, dtype=np.float64)
    values = {}
    for name, (a, b, axis) in _DEFINITIONS.items():
        d = float(p[fdps.index(a), axis] - p[fdps.index(b), axis])
        if not np.isfinite(d) or d <= 0:
            raise StudioError(f"FAPU {name} = {d:.3g} mm is not positive: the FDP set is not a neutral face "
                              f"with +x to the subject's left and +y up")
        values[name] = d
    return FAPU(**values)
