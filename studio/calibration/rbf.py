"""Stage (b) of calibration: a Hardy-multiquadric RBF (with a linear term)
that carries the remaining feature-point residual to the whole mesh.

After Fratarcangeli et al.: a stiff pass with all control points, then a
soft pass with the reliable ones. The RBF interpolant is linear in the values
it interpolates, and the control points sit at fixed places of the generic
face, so each pass is a fixed (V x n) matrix of cardinal functions - computed
once with scipy's RBFInterpolator on the identity matrix - and the two passes
compose into one matrix. Calibrating a face is then one matrix product.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import CalibrationError

#: Stage (b), the Hardy-multiquadric RBF with a linear term (scipy's
#: ``multiquadric`` kernel sqrt(1 + (eps r)^2), eps = 1 / shape). First a
#: stiff, smooth pass over all control points (large shape, small
#: smoothing), then a soft, local pass that is exact at its points.
RBF_STIFF_SHAPE_MM = 120.0
RBF_STIFF_SMOOTHING = 1e-3
RBF_SOFT_SHAPE_MM = 15.0


def cardinal_matrix(centres: np.ndarray, points: np.ndarray, shape_mm: float,
                    smoothing: float = 0.0) -> np.ndarray:
    """Cardinal functions of a multiquadric RBF with linear term.

    Parameters
    ----------
    centres : (n, 3) float
        Control points.
    points : (V, 3) float
        Where the interpolant is evaluated.
    shape_mm : float
        Multiquadric shape ``c`` (``sqrt(r^2 + c^2)``); larger is stiffer.
    smoothing : float
        scipy's smoothing (0 interpolates exactly).

    Returns
    -------
    (V, n) float
        Row ``i`` gives the interpolant at ``points[i]`` as weights of the values.
    """
    # (here, not at import: the operators are built once and cached, and
    # scipy.interpolate with scipy.optimize took 0.18 s of every command's start)
    from scipy.interpolate import RBFInterpolator

    try:
        rbf = RBFInterpolator(centres, np.eye(len(centres)), kernel="multiquadric",
                              epsilon=1.0 / shape_mm, degree=1, smoothing=smoothing)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise CalibrationError(f"RBF system cannot be solved: {exc}") from None
    return rbf(points)


def two_pass_operator(centres: np.ndarray, points: np.ndarray, centre_rows: np.ndarray,
                      selector_at_centres, soft_mask: np.ndarray) -> np.ndarray:
    """The composed stiff + soft RBF operator.

    Parameters
    ----------
    centres : (n, 3) float
        Control points on the generic face.
    points : (V, 3) float
        Generic vertices.
    centre_rows : (n,) int
        Feature-point row of each control point.
    selector_at_centres : sparse (n, V)
        Feature-point weights of the control points (to measure the residual
        left after the first pass exactly as feature points are measured).
    soft_mask : (n,) bool
        Control points used by the exact second pass.

    Returns
    -------
    (V, n) float
        Displacement of every vertex per unit residual at each control point.
    """
    w1 = cardinal_matrix(centres, points, RBF_STIFF_SHAPE_MM, RBF_STIFF_SMOOTHING)
    soft = np.flatnonzero(soft_mask)
    w2 = cardinal_matrix(centres[soft], points, RBF_SOFT_SHAPE_MM, 0.0)
    # residual left at the soft points after pass 1: (I - S W1)[soft]
    left = -np.asarray(selector_at_centres[soft] @ w1)
    left[np.arange(len(soft)), soft] += 1.0
    return w1 + w2 @ left
