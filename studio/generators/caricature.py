"""Caricatures and anti-caricatures of a feature-point set (after
Mena-Chalco et al., section IV, and the classic exaggeration of the
difference from the mean face).

Two ways, both arrays in, arrays out:

- **difference**: every feature point's offset from the mean face, scaled by
  the factor. Measured in population SD per feature (the PCA model's
  whitened scores) this is the same uniform scaling, so the skin's offset
  grows by the factor; the pupils, teeth and tongue then take the rigid motion
  of the skin around them, so the whole set's Mahalanobis distance grows a
  little less (x1.41-1.53 at factor 1.5; :func:`achieved` measures it);
- **proportions**: the face's proportions vector (``rules/proportions.toml``,
  in population SD units) is exaggerated -- the ``top`` most distinctive
  proportions (or named ones) by the factor, or all weighted by how
  distinctive each is -- and the face changes as little as possible along
  the population's modes of variation (least Mahalanobis change,
  Gauss-Newton) to take on the new proportions while the others keep theirs.

The result is an FDP set; the studio's calibration (statistical prior plus
RBF) carries it to the mesh, so caricatures beyond the statistical model are
reachable, with the rigid parts rigid and the skin unfolded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.rigid import kabsch
from ..base.constants import CARICATURE_MAX_FACTOR
from ..base.errors import StudioError
from ..population.proportions import ProportionStats

#: Gauss-Newton iterations of the proportions caricature.
CARICATURE_ITERATIONS = 8
#: Finite-difference step for the proportions' Jacobian (mm).
CARICATURE_STEP_MM = 0.01
#: Weight of the change against the proportions' targets: missing a target by
#: one population SD costs as much as moving this many SD along a mode.
CARICATURE_SD_PER_MODE = 10.0
#: How firmly the proportions not being exaggerated keep their values,
#: relative to the ones being changed.
CARICATURE_OTHERS_WEIGHT = 0.3

MODES = ("difference", "proportions")


@dataclass(frozen=True)
class CaricatureAchieved:
    """What the calibrated heads show of a caricature (not what its FDP set asked).

    Attributes
    ----------
    factor : float
        The factor asked for.
    mahalanobis_source, mahalanobis_made : float
        Mahalanobis distances of the source's and the caricature's calibrated
        meshes' own feature points.
    median_error_mm, max_error_mm : float
        The caricature mesh's feature points from its FDP set.
    worst_point : str
        The feature point of ``max_error_mm``.
    """

    factor: float
    mahalanobis_source: float
    mahalanobis_made: float
    median_error_mm: float
    max_error_mm: float
    worst_point: str

    @property
    def growth(self) -> float:
        """Achieved Mahalanobis growth on the meshes (the factor, less what the rigid parts keep)."""
        return self.mahalanobis_made / self.mahalanobis_source if self.mahalanobis_source > 0 else float("nan")


def achieved(mahalanobis, factor: float, source_points: np.ndarray, made_points: np.ndarray,
             error_mm: np.ndarray, ids) -> CaricatureAchieved:
    """The figures of :class:`CaricatureAchieved`.

    Parameters
    ----------
    mahalanobis : callable
        (84, 3) FDP set -> Mahalanobis distance (the FDP model's).
    factor : float
    source_points, made_points : (84, 3) float
        The calibrated meshes' own feature points.
    error_mm : (84,) float
        The caricature's calibration errors (mesh from its FDP set).
    ids : sequence of str
        Feature-point ids, row order.
    """
    error = np.asarray(error_mm, dtype=np.float64)
    worst = int(np.argmax(error))
    return CaricatureAchieved(float(factor), float(mahalanobis(source_points)), float(mahalanobis(made_points)),
                              float(np.median(error)), float(error[worst]), str(ids[worst]))


@dataclass(frozen=True)
class Caricature:
    """A caricatured FDP set.

    Attributes
    ----------
    points : (84, 3) float
        Millimetres, the source's frame.
    factor : float
    mode : str
        "difference" or "proportions".
    selected : tuple of str
        The proportions exaggerated (proportions mode; all of them otherwise).
    z_before, z_after : (P,) float
        The proportions vector (population SD units) of the source and the result.
    target : (P,) float or None
        What the proportions mode aimed at.
    """

    points: np.ndarray
    factor: float
    mode: str
    selected: tuple[str, ...]
    z_before: np.ndarray
    z_after: np.ndarray
    target: np.ndarray | None = None

    @property
    def distinctiveness(self) -> float:
        """Length of the result's proportions vector (population SD units)."""
        return float(np.linalg.norm(self.z_after))


def check_factor(factor) -> float:
    """An exaggeration factor, checked: finite, 0 .. ``CARICATURE_MAX_FACTOR``."""
    try:
        f = float(factor)
    except (TypeError, ValueError):
        raise StudioError(f"factor must be a number, not {factor!r}") from None
    if not np.isfinite(f):
        raise StudioError(f"factor must be a finite number, not {factor!r}")
    if not 0.0 <= f <= CARICATURE_MAX_FACTOR:
        raise StudioError(f"factor must be between 0 (the mean face) and {CARICATURE_MAX_FACTOR:g}, not {f:g} "
                          "(1 is the face itself, below 1 an anti-caricature)")
    return f


def exaggerate_difference(points: np.ndarray, mean: np.ndarray, factor: float) -> np.ndarray:
    """``mean + factor * (points - mean)`` in the mean face's frame: the face
    is moved rigidly onto the mean, exaggerated, and moved back (so a face in
    any pose gets the same caricature, and a pose is not exaggerated).

    Parameters
    ----------
    points, mean : (84, 3) float

    Returns
    -------
    (84, 3) float
    """
    rot, trans = kabsch(points, mean)
    aligned = points @ rot.T + trans
    out = mean + factor * (aligned - mean)
    return (out - trans) @ rot


def carry_parts(source: np.ndarray, result: np.ndarray, parts: tuple[tuple[np.ndarray, np.ndarray], ...]
                ) -> np.ndarray:
    """Rigid parts moved with the skin around them, not exaggerated on their own.

    An eyeball or the teeth exaggerated independently of the lids or lips
    around them would push through the skin; instead each part's feature
    points take the best rigid motion (Kabsch) of its surrounding skin
    points from ``source`` to ``result``.

    Parameters
    ----------
    source, result : (84, 3) float
    parts : tuple of ((k,) int, (m,) int)
        Per part: its feature-point rows and the rows of the skin points it follows.
    """
    out = np.array(result, dtype=np.float64)
    for rows, follows in parts:
        if len(rows) and len(follows):
            rot, trans = kabsch(source[follows], result[follows])
            out[rows] = source[rows] @ rot.T + trans
    return out


def proportion_targets(z: np.ndarray, factor: float, top: int | None = None,
                       chosen: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Target proportions vector and which entries it changes.

    Parameters
    ----------
    z : (P,) float
        The face's proportions vector.
    top : int, optional
        Exaggerate the ``top`` most distinctive (largest |z|) by ``factor``.
    chosen : (P,) bool, optional
        Exaggerate exactly these by ``factor``.

    Without ``top`` or ``chosen`` every proportion is exaggerated, weighted
    by its distinctiveness: z * (1 + (factor - 1) |z| / max |z|).

    Returns
    -------
    target : (P,) float
    selected : (P,) bool
    """
    z = np.asarray(z, dtype=np.float64)
    if chosen is not None:
        selected = np.asarray(chosen, dtype=bool)
        return np.where(selected, factor * z, z), selected
    if top is not None:
        selected = np.zeros(len(z), dtype=bool)
        selected[np.argsort(-np.abs(z), kind="stable")[:top]] = True
        return np.where(selected, factor * z, z), selected
    weight = np.abs(z) / max(float(np.abs(z).max()), 1e-12)
    return z * (1.0 + (factor - 1.0) * weight), np.ones(len(z), dtype=bool)


def exaggerate_proportions(points: np.ndarray, stats: ProportionStats, target: np.ndarray, modes: np.ndarray,
                           selected: np.ndarray | None = None,
                           iterations: int = CARICATURE_ITERATIONS) -> np.ndarray:
    """Change a face as little as possible, in the population's own terms, to
    take on proportions ``target``.

    The feature points move along the statistical model's modes of variation
    (``modes``: each a population SD of movement), so a caricatured nose
    takes its neighbourhood along the way real faces vary, and the least
    Mahalanobis change reaching the target is sought: Gauss-Newton with the
    proportions' distance from the target (population SD) and the change in
    the modes (units of ``1 / CARICATURE_SD_PER_MODE``) as residuals; the
    Jacobian by forward differences, every perturbed set in one batch.

    Parameters
    ----------
    points : (84, 3) float
    stats : ProportionStats
    target : (P,) float
        Proportions vector to reach (population SD units).
    modes : (t, 252) float
        The model's components times their SD (mm per SD).
    selected : (P,) bool, optional
        The proportions being changed; the others hold on to theirs with
        weight ``CARICATURE_OTHERS_WEIGHT`` (proportions that share a measure
        cannot all be kept).

    Returns
    -------
    (84, 3) float
    """
    x0 = np.asarray(points, dtype=np.float64).reshape(-1)
    n = len(x0)
    w = np.zeros(len(modes))
    step = CARICATURE_STEP_MM
    lam = 1.0 / CARICATURE_SD_PER_MODE
    weight = np.ones(len(target)) if selected is None else np.where(selected, 1.0, CARICATURE_OTHERS_WEIGHT)
    for _ in range(iterations):
        x = x0 + w @ modes
        z = stats.z(x.reshape(-1, 3))
        probe = x[None] + step * np.eye(n)
        jac = ((stats.z(probe.reshape(n, -1, 3)) - z).T / step) @ modes.T  # (P, t)
        a = np.vstack([weight[:, None] * jac, lam * np.eye(len(w))])
        b = -np.r_[weight * (z - target), lam * w]
        try:
            dw, *_ = np.linalg.lstsq(a, b, rcond=None)
        except np.linalg.LinAlgError as exc:
            raise StudioError(f"the proportions caricature did not converge ({exc})") from None
        w = w + dw
        if np.abs(dw).max() < 1e-5:
            break
    return (x0 + w @ modes).reshape(-1, 3)


def caricature(points: np.ndarray, mean: np.ndarray, stats: ProportionStats, factor: float,
               top: int | None = None, names: tuple[str, ...] | None = None,
               modes: np.ndarray | None = None, parts: tuple = ()) -> Caricature:
    """A caricature (factor > 1) or anti-caricature (factor < 1) of an FDP set.

    Parameters
    ----------
    points : (84, 3) float
    mean : (84, 3) float
        The population's mean face.
    stats : ProportionStats
    factor : float
        0 .. ``CARICATURE_MAX_FACTOR``.
    top : int, optional
        Exaggerate the ``top`` most distinctive proportions.
    names : tuple of str, optional
        Exaggerate these proportions. Without ``top`` or ``names``: the
        difference from the mean face, over all feature points.
    modes : (t, 252) float
        The statistical model's modes (mm per population SD); needed by the
        proportions caricature.
    parts : tuple of ((k,) int, (m,) int)
        The rigid parts' feature-point rows and the skin rows each follows
        (:func:`carry_parts`).

    Returns
    -------
    Caricature
    """
    factor = check_factor(factor)
    p = np.asarray(points, dtype=np.float64)
    if p.shape != (84, 3) or not np.isfinite(p).all():
        raise StudioError(f"points must be 84 finite (x, y, z) feature points, not shape {p.shape}")
    z0 = stats.z(p)
    names_all = stats.proportions.names
    if top is not None and names:
        raise StudioError("choose the proportions by top or by name, not both")
    if top is None and not names:
        out = carry_parts(p, exaggerate_difference(p, mean, factor), parts)
        return Caricature(out, factor, "difference", names_all, z0, stats.z(out))
    chosen = None
    if names:
        chosen = np.zeros(len(names_all), dtype=bool)
        chosen[[stats.proportions.index(n) for n in names]] = True
    elif not isinstance(top, (int, np.integer)) or isinstance(top, bool) or not 1 <= top <= len(names_all):
        raise StudioError(f"top must be a whole number from 1 to {len(names_all)}, not {top!r}")
    target, selected = proportion_targets(z0, factor, None if names else int(top), chosen)
    if modes is None:
        raise StudioError("the proportions caricature needs the model's modes")
    out = carry_parts(p, exaggerate_proportions(p, stats, target, modes, selected), parts)
    return Caricature(out, factor, "proportions", tuple(np.array(names_all)[selected]), z0, stats.z(out), target)
