"""Box-bounded linear least squares, warm-started from a guess of the active bounds.

Animation solves one small problem per frame, ``min |a x - b|`` with
``lo <= x <= hi``, and neighbouring frames press on nearly the same bounds.
A primal-dual active-set iteration started from the previous frame's bounds
usually ends after one or two Cholesky solves of the (n, n) normal matrix,
against the dozens of least-squares solves of a cold BVLS. The problems are
strictly convex (a ridge row per unknown), so the minimiser is unique and the
answer is the one :func:`scipy.optimize.lsq_linear` gives; when the iteration
does not settle, that is what is called.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.optimize import lsq_linear

from ..base.errors import StudioError

#: Active-set rounds of the warm-started solver before it hands a frame's
#: problem to scipy's BVLS, and its optimality tolerance (relative to the
#: size of the gradient's terms).
MAX_ROUNDS = 12
KKT_TOLERANCE = 1e-12


@dataclass(frozen=True)
class BoundedSolution:
    """A bounded least-squares minimiser and which bounds it rests on."""

    x: np.ndarray  #: (n,) float
    at_lower: np.ndarray  #: (n,) bool
    at_upper: np.ndarray  #: (n,) bool
    rounds: int  #: active-set rounds used (0: solved by scipy's BVLS)


def bounded_lstsq(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  start: BoundedSolution | None = None) -> BoundedSolution:
    """Minimise ``|a x - b|`` subject to ``lo <= x <= hi``.

    Parameters
    ----------
    a : (m, n) float
        Full column rank (e.g. with a ridge row per unknown).
    b : (m,) float
    lo, hi : (n,) float
        Bounds, ``lo <= hi``.
    start : BoundedSolution, optional
        A neighbouring problem's solution: its active bounds start the search.

    Returns
    -------
    BoundedSolution
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    h = a.T @ a
    g = a.T @ b
    n = len(g)
    if start is not None and len(start.x) == n:
        low, up = start.at_lower.copy(), start.at_upper.copy()
    else:
        low, up = np.zeros(n, bool), np.zeros(n, bool)
    scale = np.abs(h).max() * max(np.abs(hi).max(), np.abs(lo).max(), 1.0) + np.abs(g).max()
    tol = KKT_TOLERANCE * max(scale, 1e-300)
    seen = set()
    for rounds in range(1, MAX_ROUNDS + 1):
        x = np.where(low, lo, np.where(up, hi, 0.0))
        free = ~(low | up)
        if free.any():
            rhs = g[free] - h[np.ix_(free, ~free)] @ x[~free]
            try:
                x[free] = cho_solve(cho_factor(h[np.ix_(free, free)]), rhs)
            except LinAlgError:
                break  # not positive definite: let BVLS decide
        grad = h @ x - g
        below, above = free & (x < lo - tol), free & (x > hi + tol)
        pull_low, pull_up = low & (grad < -tol), up & (grad > tol)
        if not (below.any() or above.any() or pull_low.any() or pull_up.any()):
            return BoundedSolution(np.clip(x, lo, hi), low, up, rounds)
        key = (low.tobytes(), up.tobytes())
        if key in seen:
            break  # cycling
        seen.add(key)
        low = (low & ~pull_low) | below
        up = (up & ~pull_up) | above
    try:
        sol = lsq_linear(a, b, bounds=(lo, hi), method="bvls")
    except (LinAlgError, ValueError) as e:
        raise StudioError(f"bounded least squares failed: {e}") from e
    x = sol.x
    span = np.maximum(hi - lo, 1e-12)
    return BoundedSolution(x, (x - lo) <= 1e-12 * span, (hi - x) <= 1e-12 * span, 0)
