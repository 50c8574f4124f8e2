"""Deterministic truncated-normal sampling of model coefficients.

Face ``i`` of a run with seed ``s`` always draws from the stream
``numpy.random.default_rng([s, i])``, so a face does not depend on how many
faces are made, in which order, or on how many workers make them.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

from ..base.errors import StudioError


def check_sigma(sigma: float) -> float:
    """Validate a truncation limit in standard deviations."""
    try:
        value = float(sigma)
    except (TypeError, ValueError):
        raise StudioError(f"sigma must be a number, not {sigma!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise StudioError(f"sigma must be a positive number of standard deviations, not {sigma!r}")
    if value > 10:
        raise StudioError(f"sigma {value:g} is beyond 10 standard deviations: faces would not be plausible")
    return value


def check_seed(seed: int) -> int:
    """Validate a seed (a non-negative integer)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise StudioError(f"seed must be a non-negative integer, not {seed!r}")
    return int(seed)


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
