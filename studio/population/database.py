"""The facial database: a population of real-face-statistics heads described
by their 84 MPEG-4 feature points and the identikit measures.

Faces are drawn from the ICT identity space (light-stage scans of real
people): each mode's weight is standard normal truncated at ``±sigma``.
Each face is the ICT head for those weights with its rigid parts (eyeballs,
mouth interior) kept rigid, exactly as calibration builds faces, and its
feature points are read off that head.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

from ..calibration.rigid import load_rigid_parts, place_rigid_parts
from ..base.constants import DATABASE_SEED
from ..base.errors import StudioError
from ..generic.feature_points import FeaturePointSet, load_feature_points
from ..generic.mesh import GenericMesh, load_generic_mesh
from .measures import MeasureSet, load_measures
from ..base.checks import check_count, check_seed, check_sigma
from ..base.threads import one_blas_thread
from .sampling import truncated_normal_batch

log = logging.getLogger(__name__)

#: Default size and per-mode truncation (in SD) of the facial database drawn
#: from the ICT identity space (its default seed, DATABASE_SEED, is in
#: studio/base/constants.py: the CLI reads it too).
DATABASE_SIZE = 500
DATABASE_SIGMA = 3.0
#: Percentiles reported for every measure.
SUMMARY_PERCENTILES = (1, 5, 25, 50, 75, 95, 99)

#: Largest database the CLI builds in one go.
MAX_DATABASE_SIZE = 100_000


def identity_heads(coefficients: np.ndarray, mesh: GenericMesh | None = None,
                   fdps: FeaturePointSet | None = None) -> np.ndarray:
    """ICT heads for identity weights, rigid parts kept rigid.

    Parameters
    ----------
    coefficients : (n, M) float

    Returns
    -------
    (n, V, 3) float64
        Millimetres.
    """
    mesh = mesh or load_generic_mesh()
    fdps = fdps or load_feature_points()
    parts = load_rigid_parts()
    heads = mesh.identity_vertices(np.atleast_2d(coefficients))
    for k in range(len(heads)):
        heads[k] = place_rigid_parts(mesh.vertices, heads[k], parts, fdps)
    return heads


def identity_fdps(coefficients: np.ndarray, chunk: int = 32) -> np.ndarray:
    """Feature points of the ICT heads for identity weights: (n, 84, 3)."""
    fdps = load_feature_points()
    coefficients = np.atleast_2d(coefficients)
    out = np.empty((len(coefficients), len(fdps), 3))
    for start in range(0, len(coefficients), chunk):
        block = coefficients[start:start + chunk]
        # every block padded to ``chunk`` rows: the float32 matrix product picks
        # its kernels (and so its rounding) by the matrices' sizes, and face i
        # must come out the same in a database of any size (only (seed, i) count)
        padded = np.zeros((chunk, block.shape[1]), dtype=block.dtype)
        padded[:len(block)] = block
        heads = identity_heads(padded, fdps=fdps)[:len(block)]
        out[start:start + len(heads)] = fdps.positions(heads)
    return out


@dataclass
class FaceDatabase:
    """A population of faces: identity weights, feature points, measures.

    Attributes
    ----------
    seed : int
    sigma : float
        Per-mode truncation, standard deviations.
    coefficients : (n, M) float
        ICT identity weights.
    fdps : (n, 84, 3) float
        Feature points, millimetres.
    measures : (n, m) float
        Identikit measures (units per ``measure_set``).
    """

    seed: int
    sigma: float
    coefficients: np.ndarray
    fdps: np.ndarray
    measures: np.ndarray
    fdp_ids: tuple[str, ...]
    measure_set: MeasureSet = field(repr=False)

    def __len__(self) -> int:
        return len(self.coefficients)

    @property
    def measure_names(self) -> tuple[str, ...]:
        return self.measure_set.names

    def summary(self) -> list[dict]:
        """Per-measure statistics: mean, SD, min, max and percentiles."""
        rows = []
        for k, m in enumerate(self.measure_set.measures):
            x = self.measures[:, k]
            row = {"measure": m.name, "unit": m.unit, "mean": float(x.mean()), "sd": float(x.std(ddof=1)),
                   "min": float(x.min()), "max": float(x.max())}
            for p, v in zip(SUMMARY_PERCENTILES, np.percentile(x, SUMMARY_PERCENTILES)):
                row[f"p{p}"] = float(v)
            rows.append(row)
        return rows

    def columns(self) -> dict[str, np.ndarray]:
        """The database as named columns (one row per face)."""
        cols: dict[str, np.ndarray] = {"face": np.arange(len(self)), "seed": np.full(len(self), self.seed)}
        for k, name in enumerate(self.measure_names):
            cols[name] = self.measures[:, k]
        for k, pid in enumerate(self.fdp_ids):
            for c, axis in enumerate("xyz"):
                cols[f"fdp_{pid}_{axis}"] = self.fdps[:, k, c]
        for j in range(self.coefficients.shape[1]):
            cols[f"identity_{j:03d}"] = self.coefficients[:, j]
        return cols


def build_database(count: int = DATABASE_SIZE, seed: int = DATABASE_SEED,
                   sigma: float = DATABASE_SIGMA) -> FaceDatabase:
    """Draw a facial database from the ICT identity space.

    Parameters
    ----------
    count : int
        Number of faces (at least 2 for statistics).
    seed : int
        Run seed; face ``i`` depends only on ``(seed, i)``.
    sigma : float
        Per-mode truncation in standard deviations.

    Returns
    -------
    FaceDatabase
    """
    count = check_count(count, maximum=MAX_DATABASE_SIZE)
    if count < 2:
        raise StudioError("count must be at least 2 for a database")
    seed, sigma = check_seed(seed), check_sigma(sigma)
    mesh = load_generic_mesh()
    coefficients = truncated_normal_batch(seed, 0, count, mesh.n_modes, sigma)
    with one_blas_thread():  # the products' last bits depend on the BLAS thread count: one, everywhere
        points = identity_fdps(coefficients)
    measure_set = load_measures()
    log.info("facial database: %d faces, seed %d, sigma %g", count, seed, sigma)
    return FaceDatabase(seed=seed, sigma=sigma, coefficients=coefficients, fdps=points,
                        measures=measure_set.evaluate(points), fdp_ids=load_feature_points().ids,
                        measure_set=measure_set)


_cache: dict[tuple, FaceDatabase] = {}


def database_artifact_key(count: int = DATABASE_SIZE, seed: int = DATABASE_SEED,
                          sigma: float = DATABASE_SIGMA) -> str:
    """The cache key of a database (:mod:`studio.base.cache`): the ICT archive,
    the feature points and rigid parts, the code that draws it, its arguments."""
    import sys

    from ..base.cache import artifact_key
    from ..base.paths import generic_face_dir
    from ..generic.mesh import archive_path

    modules = [sys.modules[__name__], sys.modules[truncated_normal_batch.__module__],
               sys.modules[place_rigid_parts.__module__], sys.modules[load_generic_mesh.__module__],
               sys.modules[load_feature_points.__module__]]
    return artifact_key("database", 1, [archive_path(), generic_face_dir() / "feature_points.toml",
                                        generic_face_dir() / "parts.toml"], modules, [count, seed, float(sigma)])


def cached_database(count: int = DATABASE_SIZE, seed: int = DATABASE_SEED,
                    sigma: float = DATABASE_SIGMA) -> FaceDatabase:
    """:func:`build_database`, read from the cache folder when it was built before
    (byte for byte the same arrays; see :mod:`studio.base.cache`)."""
    from ..base.cache import Artifact, load_or_build

    def build() -> dict[str, np.ndarray]:
        db = build_database(count, seed, sigma)
        return {"coefficients": db.coefficients, "fdps": db.fdps}

    arrays = load_or_build(Artifact("database", database_artifact_key(count, seed, sigma), build,
                                    f"the facial database ({count} faces)", 3.0))
    measure_set = load_measures()
    return FaceDatabase(seed=seed, sigma=float(sigma), coefficients=arrays["coefficients"], fdps=arrays["fdps"],
                        measures=measure_set.evaluate(arrays["fdps"]), fdp_ids=load_feature_points().ids,
                        measure_set=measure_set)


def default_database() -> FaceDatabase:
    """The studio's reference database (built once, then read from the cache folder)."""
    key = (DATABASE_SIZE, DATABASE_SEED, DATABASE_SIGMA, os.environ.get("FACE_STUDIO_HOME"))
    if key not in _cache:
        _cache[key] = cached_database()
    return _cache[key]
