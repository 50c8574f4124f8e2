"""Deterministic truncated-normal sampling of model coefficients.

Face ``i`` of a run with seed ``s`` always draws from the stream
``numpy.random.default_rng([s, i])``, so a face does not depend on how many
faces are made, in which order, or on how many workers make them.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

from ..base.checks import check_seed, check_sigma


def truncated_normal(seed: int, index: int, n: int, sigma: float) -> np.ndarray:
    """One face's ``n`` standard-normal coefficients truncated to ``[-sigma, sigma]``.

    Parameters
    ----------
    seed, index : int
        Stream key: run seed and face index.
    n : int
        Number of coefficients.
    sigma : float
        Truncation limit in standard deviations.

    Returns
    -------
    (n,) float64
    """
    rng = np.random.default_rng([check_seed(seed), int(index)])
    lo = ndtr(-sigma)
    u = rng.uniform(lo, 1.0 - lo, size=n)
    return ndtri(u)


def truncated_normal_batch(seed: int, start: int, count: int, n: int, sigma: float) -> np.ndarray:
    """``count`` faces' coefficients, faces ``start .. start + count - 1``: (count, n)."""
    sigma = check_sigma(sigma)
    return np.stack([truncated_normal(seed, start + i, n, sigma) for i in range(count)]) if count else np.zeros((0, n))
