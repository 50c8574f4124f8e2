"""Which random faces a crowd is made of: distinct, within limits, repeatable.

Candidate ``i`` of a seed is the random face ``i`` of that seed (its PCA
scores depend on ``(seed, i)`` only). Candidates are taken in index order and
a candidate joins the crowd when its measures lie in the asked ranges and
its Mahalanobis distance in the FDP model (the Euclidean distance of the
scores in SD units) to every face already in the crowd is at least the
minimum distance. The decision is made here, in one process, before any
face is built: the crowd is the same whatever the number of workers, and a
resumed run picks the same faces. A KD-tree over the faces accepted so far
answers "is any face within the minimum distance?" per batch of candidates;
inside a batch the few pairs are compared directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import StudioError
from ..population.sampling import check_seed, check_sigma, truncated_normal_batch

#: Candidates scored per step (the measures need their FDP sets).
BATCH = 2048
#: Candidates tried per face asked for before giving up (limits too tight).
MAX_TRIES_PER_FACE = 50


@dataclass(frozen=True)
class CrowdPlan:
    """The faces of a crowd, in id order."""

    seed: int
    sigma: float
    min_distance: float
    ranges: dict[str, tuple[float, float]]
    candidates: np.ndarray  #: (N,) int, candidate index of face id k
    scores: np.ndarray  #: (N, t) float, PCA scores in SD units
    measures: np.ndarray  #: (N, m) float, every measure of rules/measures.toml
    measure_names: tuple[str, ...]
    tried: int  #: candidates scored (whole batches)

    def __len__(self) -> int:
        return len(self.candidates)

    def closest_pair(self) -> float:
        """Smallest Mahalanobis distance between two faces of the crowd (inf for one face)."""
        if len(self) < 2:
            return float("inf")
        d, _ = cKDTree(self.scores).query(self.scores, k=2)
        return float(d[:, 1].min())


def check_ranges(ranges: dict, names: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """Measure ranges ``{name: (low, high)}`` in each measure's unit, checked."""
    out = {}
    for name, bounds in (ranges or {}).items():
        if name not in names:
            raise StudioError(f"unknown measure {name!r} in a range; known: {', '.join(names)}")
        try:
            low, high = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise StudioError(f"range of {name} must be two numbers, low and high") from None
        if not (np.isfinite(low) and np.isfinite(high)) or low >= high:
            raise StudioError(f"range of {name} must be finite with low < high, not {low:g}..{high:g}")
        out[name] = (low, high)
    return out


def parse_range(text: str) -> tuple[str, tuple[float, float]]:
    """``nose_length=40:55`` -> ("nose_length", (40.0, 55.0))."""
    name, sep, span = str(text).partition("=")
    low, colon, high = span.partition(":")
    if not sep or not colon or not name.strip():
        raise StudioError(f"range {text!r} does not parse; write measure=low:high, e.g. nose_length=40:55")
    try:
        return name.strip(), (float(low), float(high))
    except ValueError:
        raise StudioError(f"range {text!r}: low and high must be numbers") from None


def plan_crowd(studio, count: int, seed: int = 0, sigma: float = 3.0, min_distance: float = 0.0,
               ranges: dict | None = None) -> CrowdPlan:
    """Choose the ``count`` faces of a crowd.

    Parameters
    ----------
    studio : Studio
        Its FDP model, rigid parts and measures are used.
    count : int
        Faces wanted, 1 to 10,000,000.
    seed : int
    sigma : float
        Each PCA score truncated at ``±sigma`` SD.
    min_distance : float
        Least Mahalanobis distance between two faces (SD units; 0: any).
    ranges : dict, optional
        ``{measure: (low, high)}`` in the measure's unit (rules/measures.toml).

    Returns
    -------
    CrowdPlan

    Raises
    ------
    StudioError
        Bad arguments, or the limits leave too few faces
        (fewer than ``count`` among ``MAX_TRIES_PER_FACE * count`` candidates).
    """
    from ..calibration.rigid import rigid_consistent

    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 1 <= count <= 10_000_000:
        raise StudioError(f"count must be a whole number from 1 to 10,000,000, not {count!r}")
    seed, sigma = check_seed(seed), check_sigma(sigma)
    try:
        min_distance = float(min_distance)
    except (TypeError, ValueError):
        raise StudioError(f"min_distance must be a number, not {min_distance!r}") from None
    if not np.isfinite(min_distance) or min_distance < 0:
        raise StudioError(f"min_distance must be a finite number >= 0 (SD units), not {min_distance!r}")
    measures = studio.measures
    names = measures.names
    ranges = check_ranges(ranges or {}, names)
    columns = [names.index(n) for n in ranges]
    lows = np.array([ranges[n][0] for n in ranges])
    highs = np.array([ranges[n][1] for n in ranges])
    model = studio.model
    t = model.n_components
    chosen_idx, chosen_scores, chosen_measures = [], [], []
    tree, tree_size = None, 0
    start, limit = 0, MAX_TRIES_PER_FACE * count
    while len(chosen_idx) < count and start < limit:
        n = min(BATCH, limit - start)
        z = truncated_normal_batch(seed, start, n, t, sigma)
        # the FDP sets of `face-studio random` faces start .. start + n - 1
        points = rigid_consistent(model.reconstruct(z * model.sigma), studio.parts, studio.feature_points,
                                  studio.mesh.vertices)
        m = measures.evaluate(points)
        ok = np.all((m[:, columns] >= lows) & (m[:, columns] <= highs), axis=1) if columns else np.ones(n, bool)
        if min_distance > 0 and tree is not None:
            near = tree.query(z, k=1, distance_upper_bound=min_distance)[0]
            ok &= ~(near < min_distance)
        batch_kept = []
        for i in np.flatnonzero(ok):
            if min_distance > 0 and batch_kept:
                d = np.linalg.norm(z[batch_kept] - z[i], axis=1)
                if (d < min_distance).any():
                    continue
            batch_kept.append(int(i))
            if len(chosen_idx) + len(batch_kept) == count:
                break
        chosen_idx += [start + i for i in batch_kept]
        chosen_scores.append(z[batch_kept])
        chosen_measures.append(m[batch_kept])
        if min_distance > 0 and len(chosen_idx) > tree_size:
            tree = cKDTree(np.concatenate(chosen_scores))
            tree_size = len(chosen_idx)
        start += n
    if len(chosen_idx) < count:
        raise StudioError(f"only {len(chosen_idx)} of {count} faces meet the limits among {start:,} candidates "
                          f"(min distance {min_distance:g}, ranges {ranges or 'none'}): widen them")
    return CrowdPlan(seed, sigma, min_distance, ranges, np.array(chosen_idx, dtype=np.int64),
                     np.concatenate(chosen_scores), np.concatenate(chosen_measures), names, start)
