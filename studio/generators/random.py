"""Random faces within ±k SD of the population (Rudomin et al. §3.5).

Each face's PCA scores are drawn independently, standard normal truncated at
``±sigma`` per component, scaled by the component's SD; the FDP set is
``mean + P b``. Teeth, tongue and pupil points are then made a rigid copy of
the generic face's (the linear model mixes rotations, so its samples are
close to, not exactly, rigid there). Face ``i`` of seed ``s`` depends on
``(s, i)`` only.
"""

from __future__ import annotations

import numpy as np

from ..calibration.rigid import RigidPart, rigid_consistent
from ..generic.feature_points import FeaturePointSet
from ..population.pca import FDPModel
from ..base.checks import check_seed, check_sigma


def random_fdp_sets(model: FDPModel, seed: int, count: int, sigma: float, parts: tuple[RigidPart, ...],
                    fdps: FeaturePointSet, generic: np.ndarray, start: int = 0) -> np.ndarray:
    """FDP sets of random faces ``start .. start + count - 1``.

    Parameters
    ----------
    model : FDPModel
    seed : int
    count : int
    sigma : float
        Truncation in SD units, per component.
    parts, fdps, generic
        Rigid parts, feature points and generic vertices (for the rigid fix).

    Returns
    -------
    (count, 84, 3) float
        Millimetres, generic face frame.
    """
    seed, sigma = check_seed(seed), check_sigma(sigma)
    raw = model.random_fdps(seed, count, sigma, start=start)
    return rigid_consistent(raw, parts, fdps, generic)
