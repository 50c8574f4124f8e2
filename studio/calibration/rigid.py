"""Rigid motions: weighted Kabsch fits and the generic face's rigid parts.

Rigid parts (eyeballs, the mouth interior) are listed as data in
``generic_face/parts.toml``; they move as one body and never stretch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..base.errors import CalibrationError, DataFileError
from ..generic.feature_points import FeaturePointSet, load_feature_points
from ..generic.mesh import GenericMesh, load_generic_mesh
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, require, table
from ..base.paths import generic_face_dir

#: Rigid parts must keep edge lengths to this relative tolerance.
RIGID_EDGE_TOLERANCE = 1e-3

FILE_NAME = "parts.toml"
#: The kind of ``generic_face/parts.toml``.
FORMAT = DataFormat("face-studio-rigid-parts", 1, "the rigid parts of the generic face", table(
    part=entries("name", "groups", "fdp_weight", "follows")))


def kabsch(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Best rigid motion (no scaling) taking ``source`` onto ``target``.

    Parameters
    ----------
    source, target : (n, 3) float
        Corresponding points.
    weights : (n,) float, optional
        Non-negative weights (default all 1).

    Returns
    -------
    rotation : (3, 3) float
        Proper rotation (det = +1).
    translation : (3,) float
        So that ``target ~ source @ rotation.T + translation``.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    w = np.ones(len(source)) if weights is None else np.asarray(weights, dtype=np.float64)
    total = w.sum()
    if total <= 0:
        raise CalibrationError("rigid fit needs positive weights")
    w = w / total
    cs, ct = w @ source, w @ target
    cov = (source - cs).T @ ((target - ct) * w[:, None])
    try:
        u, _, vt = np.linalg.svd(cov)
    except np.linalg.LinAlgError as exc:
        raise CalibrationError(f"rigid fit failed: {exc}") from None
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, ct - rotation @ cs


@dataclass(frozen=True)
class RigidPart:
    """One rigid body of the generic face."""

    name: str
    vertices: np.ndarray  #: (n,) int64 vertex indices
    fdp_rows: np.ndarray  #: (k,) int64 feature points on the part
    fdp_weight: float  #: weight of each feature point in the rigid fit
    follow_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  #: skin points around it


@lru_cache(maxsize=2)
def load_rigid_parts(path: str | None = None) -> tuple[RigidPart, ...]:
    """The rigid parts of the generic face, with their feature points."""
    source = Path(path) if path else generic_face_dir() / FILE_NAME
    doc = load_versioned_toml(source, FORMAT)
    label = file_label(source)
    mesh: GenericMesh = load_generic_mesh()
    parts_list = doc.get("part")
    if not isinstance(parts_list, list) or not parts_list:
        raise DataFileError(f"{label}: no [[part]] tables")
    names = []
    for k, entry in enumerate(parts_list):
        where = f"{label}: part #{k + 1}"
        names.append(require(entry, "name", str, where))
    fdps: FeaturePointSet = load_feature_points(known_parts=tuple(names))
    parts = []
    seen = np.zeros(mesh.n_vertices, dtype=bool)
    for name, entry in zip(names, parts_list):
        where = f"{label}: part {name}"
        groups = require(entry, "groups", list, where)
        idx = mesh.group_indices(tuple(groups))
        if seen[idx].any():
            raise DataFileError(f"{where}: shares vertices with another part")
        seen[idx] = True
        weight = float(require(entry, "fdp_weight", (int, float), where))
        if weight <= 0:
            raise DataFileError(f"{where}: fdp_weight must be positive")
        rows = fdps.part_rows(name)
        used = fdps.selector[rows].tocoo().col
        if len(rows) and not np.isin(used, idx).all():
            raise DataFileError(f"{where}: a feature point of the part lies off its vertices")
        follows = entry.get("follows", [])
        if not isinstance(follows, list) or not all(isinstance(f, str) for f in follows):
            raise DataFileError(f"{where}: follows must be a list of feature-point ids")
        try:
            follow = np.array([fdps.index(f) for f in follows], dtype=np.int64)
        except DataFileError as exc:
            raise DataFileError(f"{where}: follows: {exc}") from None
        if np.isin(follow, rows).any() or (0 < len(follow) < 3):
            raise DataFileError(f"{where}: follows needs 3 or more skin feature points, not the part's own")
        parts.append(RigidPart(name, idx, rows, weight, follow))
    return tuple(parts)


def place_rigid_parts(generic: np.ndarray, deformed: np.ndarray, parts: tuple[RigidPart, ...],
                      fdps: FeaturePointSet, targets: np.ndarray | None = None) -> np.ndarray:
    """Replace each rigid part of a deformed mesh by the generic part, rigidly moved.

    The motion best fits the deformed part, with the part's feature points
    weighted heavily towards their targets (default: their deformed positions).

    Parameters
    ----------
    generic : (V, 3) float
        Generic mesh.
    deformed : (V, 3) float
        The non-rigidly deformed mesh.
    parts : tuple of RigidPart
    fdps : FeaturePointSet
    targets : (84, 3) float, optional
        Where the feature points should land.

    Returns
    -------
    (V, 3) float
        ``deformed`` with rigid parts replaced.
    """
    out = np.array(deformed, dtype=np.float64, copy=True)
    rows = np.concatenate([p.fdp_rows for p in parts])
    # only the parts' own rows of the selector are needed
    sel = fdps.selector[rows]
    generic_fdp = np.zeros((len(fdps), 3))
    generic_fdp[rows] = sel @ generic
    goal = np.zeros((len(fdps), 3))
    goal[rows] = sel @ deformed if targets is None else np.asarray(targets, dtype=np.float64)[rows]
    for part in parts:
        src = np.concatenate([generic[part.vertices], generic_fdp[part.fdp_rows]])
        dst = np.concatenate([deformed[part.vertices], goal[part.fdp_rows]])
        w = np.concatenate([np.ones(len(part.vertices)), np.full(len(part.fdp_rows), part.fdp_weight)])
        rot, trans = kabsch(src, dst, w)
        out[part.vertices] = generic[part.vertices] @ rot.T + trans
    return out


def rigid_consistent(points: np.ndarray, parts: tuple[RigidPart, ...], fdps: FeaturePointSet,
                     generic: np.ndarray) -> np.ndarray:
    """Project each rigid part's feature points onto a rigid motion of the generic part's.

    An FDP set whose teeth or tongue points are not a rigid copy of the
    generic face's cannot be met by a face with rigid teeth; statistical
    samples are close to rigid but not exactly (a PCA mixes rotations
    linearly). This returns the nearest realisable set.

    Parameters
    ----------
    points : (84, 3) or (n, 84, 3) float
    parts : tuple of RigidPart
    fdps : FeaturePointSet
    generic : (V, 3) float
        Generic mesh.

    Returns
    -------
    Same shape as ``points``.
    """
    p = np.array(points, dtype=np.float64, copy=True)
    batch = p if p.ndim == 3 else p[None]
    ref = fdps.positions(generic)
    for part in parts:
        rows = part.fdp_rows
        if not len(rows):
            continue
        for one in batch:
            if len(rows) < 3:
                one[rows] = ref[rows] + (one[rows] - ref[rows]).mean(axis=0)
            else:
                rot, trans = kabsch(ref[rows], one[rows])
                one[rows] = ref[rows] @ rot.T + trans
    return p
