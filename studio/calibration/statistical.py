"""Stage (a) of calibration: the ICT identity weights that best reproduce an
FDP set under the N(0, 1) prior.

The FDPs of the ICT head for weights ``w`` are linear in ``w``:
``f(w) = f0 + A w`` with ``A = S D`` (``S`` the feature-point selector, ``D``
the identity modes), so the MAP weights solve a small ridge system.

FDP sets are given in the generic face's frame (the FDP file's frame). With
``pose="rigid"`` an unknown rigid pose is estimated too, by alternating with a
weighted Kabsch fit; the result is then independent of how the FDP set is
placed and turned, at a price: what of an identity looks like a head
movement on the 84 points is absorbed by the pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.errors import CalibrationError, StudioError
from ..generic.feature_points import FeaturePointSet
from ..generic.mesh import GenericMesh
from .rigid import kabsch

#: Stage (a), the statistical fit: the FDP residual is modelled as Gaussian
#: noise of this SD (mm) against the N(0, 1) prior on each ICT identity
#: weight; the ridge weight is its square. Feature points on rigid parts do
#: not enter stage (a): the ICT modes scale eyes and teeth, the studio keeps
#: them rigid, so those points do not follow the linear model.
CALIBRATION_NOISE_MM = 0.1
#: Relative weight of low-quality feature points in stage (a).
LOW_QUALITY_WEIGHT = 0.5
#: Alternations of rigid alignment and identity fit in stage (a) when the
#: FDP set's pose is unknown (``pose="rigid"``).
CALIBRATION_ITERATIONS = 4

POSES = ("model", "rigid")


@dataclass(frozen=True)
class IdentityFit:
    """Result of stage (a)."""

    coefficients: np.ndarray  #: (M,) ICT identity weights
    rotation: np.ndarray  #: (3, 3) model frame -> FDP set frame
    translation: np.ndarray  #: (3,)
    fdps: np.ndarray  #: (84, 3) model FDPs in the FDP set's frame


class IdentityFitter:
    """Precomputed ridge solve of the FDP -> identity-weight fit.

    Parameters
    ----------
    mesh : GenericMesh
    fdps : FeaturePointSet
    noise_mm : float
        SD of the FDP residual against the unit prior; sets the ridge weight.
    low_quality_weight : float
        Weight of low-quality feature points (high-quality ones weigh 1).
    """

    def __init__(self, mesh: GenericMesh, fdps: FeaturePointSet,
                 noise_mm: float = CALIBRATION_NOISE_MM, low_quality_weight: float = LOW_QUALITY_WEIGHT):
        self.f0 = fdps.positions(mesh.vertices)  # (84, 3)
        sel = fdps.selector
        deltas = mesh.identity_deltas.astype(np.float64)  # (M, V, 3)
        # A[(k, c), m] = sum_v S[k, v] D[m, v, c]
        a = np.stack([np.asarray(sel @ deltas[:, :, c].T) for c in range(3)], axis=1)  # (84, 3, M)
        self.A = a.reshape(-1, mesh.n_modes)
        skin = np.array([p == "skin" for p in fdps.parts])
        self.weights = np.where(fdps.quality, 1.0, low_quality_weight) * skin
        q = np.repeat(self.weights, 3)
        lhs = self.A.T @ (self.A * q[:, None]) + noise_mm ** 2 * np.eye(mesh.n_modes)
        try:
            self._solve = np.linalg.solve(lhs, self.A.T * q[None, :])  # (M, 252)
        except np.linalg.LinAlgError as exc:
            raise CalibrationError(f"identity fit matrix is singular: {exc}") from None

    _ARRAYS = ("f0", "A", "weights", "_solve")

    def arrays(self) -> dict[str, np.ndarray]:
        """The precomputed solve as arrays (for the disk cache; :meth:`from_arrays` restores it)."""
        return {name.lstrip("_"): getattr(self, name) for name in self._ARRAYS}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "IdentityFitter":
        """The fitter of :meth:`arrays`."""
        self = cls.__new__(cls)
        for name in self._ARRAYS:
            setattr(self, name, arrays[name.lstrip("_")])
        return self

    def weights_for(self, target: np.ndarray) -> np.ndarray:
        """MAP weights for a target in the model frame: (M,)."""
        return self._solve @ (target - self.f0).reshape(-1)

    def model_fdps(self, coefficients: np.ndarray) -> np.ndarray:
        """FDPs of the ICT head for weights (before rigid parts): (84, 3)."""
        return self.f0 + (self.A @ coefficients).reshape(-1, 3)

    def fit(self, target: np.ndarray, pose: str = "model",
            iterations: int = CALIBRATION_ITERATIONS) -> IdentityFit:
        """MAP identity weights (and pose) for a target FDP set.

        Parameters
        ----------
        target : (84, 3) float
            Millimetres.
        pose : {"model", "rigid"}
            "model": the set is in the generic face's frame; "rigid": estimate
            a rigid pose as well.

        Returns
        -------
        IdentityFit
        """
        if pose not in POSES:
            raise StudioError(f"pose must be one of {', '.join(POSES)}, not {pose!r}")
        rot, trans = np.eye(3), np.zeros(3)
        if pose == "model":
            w = self.weights_for(target)
            return IdentityFit(w, rot, trans, self.model_fdps(w))
        model = self.f0
        for _ in range(max(1, iterations)):
            rot, trans = kabsch(model, target, self.weights)
            w = self.weights_for((target - trans) @ rot)
            model = self.model_fdps(w)
        rot, trans = kabsch(model, target, self.weights)
        return IdentityFit(w, rot, trans, model @ rot.T + trans)
