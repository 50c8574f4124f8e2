"""The MPEG-4 feature-point (FDP) annotation of the generic face.

``generic_face/feature_points.toml`` is the single place that maps feature
point ids ("8.3") and names ("lip_corner_left") to the generic mesh. Each point
is a vertex or an affine combination of vertices, so the same sparse matrix
gives the feature points of any deformed copy of the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..base.constants import FDP_GROUP_SIZES, N_FDP
from ..base.errors import DataFileError
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, require, table
from ..base.paths import generic_face_dir

FILE_NAME = "feature_points.toml"
_QUALITIES = ("high", "low")
#: The kind of ``generic_face/feature_points.toml``.
FORMAT = DataFormat("face-studio-feature-points", 1, "the feature-point annotation of the generic face", table(
    point=entries("id", "name", "description", "part", "quality", "rbf", "rbf_note", "landmark68",
                  "vertex", "vertices", "weights", "chosen")))


def standard_fdp_ids() -> tuple[str, ...]:
    """The 84 MPEG-4 feature-point ids of groups 2-11, in standard order."""
    return tuple(f"{g}.{i}" for g, n in FDP_GROUP_SIZES.items() for i in range(1, n + 1))


def mirror_id_pairs(ids: tuple[str, ...], names: tuple[str, ...]) -> list[tuple[int, int]]:
    """Index pairs (left, right) of points whose names differ only by side."""
    position = {name: k for k, name in enumerate(names)}
    pairs = []
    for k, name in enumerate(names):
        if "left" in name.split("_"):
            other = "_".join("right" if w == "left" else w for w in name.split("_"))
            if other in position:
                pairs.append((k, position[other]))
    return pairs


@dataclass(frozen=True, eq=False)
class FeaturePointSet:
    """The 84 feature points as data.

    Attributes
    ----------
    ids : tuple of str
        Feature-point ids in standard order ("2.1", ..., "11.6").
    names : tuple of str
        Descriptive snake_case names, same order.
    descriptions : tuple of str
        The standard's wording, same order.
    parts : tuple of str
        "skin" or the rigid part each point belongs to.
    quality : (84,) bool
        True for high-quality (sharp, well-defined) points.
    rbf : (84,) bool
        True where the point is an RBF control point of the calibration.
    selector : scipy.sparse.csr_matrix, (84, V)
        Row k holds the affine weights of point k over the mesh vertices.
    landmark68 : dict of str to int
        Shipped 68-landmark index per reused point id.
    chosen : tuple of str
        How each location was chosen.
    """

    ids: tuple[str, ...]
    names: tuple[str, ...]
    descriptions: tuple[str, ...]
    parts: tuple[str, ...]
    quality: np.ndarray
    rbf: np.ndarray
    selector: sp.csr_matrix
    landmark68: dict[str, int]
    chosen: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.ids)

    @cached_property
    def _lookup(self) -> dict[str, int]:
        table = {i: k for k, i in enumerate(self.ids)}
        table.update({n: k for k, n in enumerate(self.names)})
        return table

    def index(self, key: str) -> int:
        """Row of a feature point given its id ("8.3") or name ("lip_corner_left")."""
        try:
            return self._lookup[key]
        except KeyError:
            raise DataFileError(f"unknown feature point {key!r}") from None

    def positions(self, vertices: np.ndarray) -> np.ndarray:
        """Feature points of a mesh.

        Parameters
        ----------
        vertices : (V, 3) or (n, V, 3) float
            Vertices of the generic mesh topology.

        Returns
        -------
        (84, 3) or (n, 84, 3) float64
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.ndim == 2:
            return np.asarray(self.selector @ vertices)
        flat = np.moveaxis(vertices, 0, 1).reshape(vertices.shape[1], -1)
        out = np.asarray(self.selector @ flat).reshape(len(self), vertices.shape[0], 3)
        return np.moveaxis(out, 1, 0)

    @cached_property
    def mirror_pairs(self) -> list[tuple[int, int]]:
        """Index pairs (left, right) of mirror-image points."""
        return mirror_id_pairs(self.ids, self.names)

    @cached_property
    def midline(self) -> np.ndarray:
        """Indices of points with neither side in their name (on the midline)."""
        sided = {k for pair in self.mirror_pairs for k in pair}
        return np.array([k for k in range(len(self)) if k not in sided], dtype=np.int64)

    def part_rows(self, part: str) -> np.ndarray:
        """Indices of the points of one part."""
        return np.array([k for k, p in enumerate(self.parts) if p == part], dtype=np.int64)


def parse_feature_points(doc: dict, n_vertices: int, where: str = f"generic_face/{FILE_NAME}",
                         known_parts: tuple[str, ...] = ()) -> FeaturePointSet:
    """Validate a parsed feature-point document and build the set.

    Parameters
    ----------
    doc : dict
        Parsed TOML (kind, version and keys already checked: :data:`FORMAT`).
    n_vertices : int
        Vertex count V of the mesh the indices refer to.
    where : str
        File name used in error messages.
    known_parts : tuple of str
        Rigid part names allowed besides "skin".

    Returns
    -------
    FeaturePointSet
    """
    points = doc.get("point")
    if not isinstance(points, list) or not points:
        raise DataFileError(f"{where}: no [[point]] tables")
    expected = standard_fdp_ids()
    by_id: dict[str, dict] = {}
    for k, entry in enumerate(points):
        label = f"{where}: point #{k + 1}"
        if not isinstance(entry, dict):
            raise DataFileError(f"{label}: not a table")
        pid = require(entry, "id", str, label)
        label = f"{where}: point {pid}"
        if pid not in expected:
            raise DataFileError(f"{label}: not an MPEG-4 feature point of groups 2-11")
        if pid in by_id:
            raise DataFileError(f"{label}: defined twice")
        by_id[pid] = entry
    missing = [i for i in expected if i not in by_id]
    if missing:
        raise DataFileError(f"{where}: missing feature points {', '.join(missing)}")

    rows, cols, vals = [], [], []
    names, descriptions, parts, chosen = [], [], [], []
    quality, rbf, landmark68 = [], [], {}
    allowed_parts = ("skin",) + tuple(known_parts)
    for row, pid in enumerate(expected):
        entry = by_id[pid]
        label = f"{where}: point {pid}"
        names.append(require(entry, "name", str, label))
        descriptions.append(require(entry, "description", str, label))
        chosen.append(require(entry, "chosen", str, label))
        part = require(entry, "part", str, label)
        if known_parts and part not in allowed_parts:
            raise DataFileError(f"{label}: unknown part {part!r}")
        parts.append(part)
        q = require(entry, "quality", str, label)
        if q not in _QUALITIES:
            raise DataFileError(f"{label}: quality must be 'high' or 'low'")
        quality.append(q == "high")
        flag = entry.get("rbf", True)
        if not isinstance(flag, bool):
            raise DataFileError(f"{label}: 'rbf' must be true or false")
        rbf.append(flag)
        if "landmark68" in entry:
            lmk = require(entry, "landmark68", int, label)
            if not 0 <= lmk < 68:
                raise DataFileError(f"{label}: landmark68 must be in 0..67")
            landmark68[pid] = lmk
        if "vertex" in entry:
            idx = [require(entry, "vertex", int, label)]
            wts = [1.0]
        else:
            idx = require(entry, "vertices", list, label)
            wts = require(entry, "weights", list, label)
            if len(idx) != len(wts) or not idx:
                raise DataFileError(f"{label}: 'vertices' and 'weights' differ in length")
            if not all(isinstance(i, int) and not isinstance(i, bool) for i in idx):
                raise DataFileError(f"{label}: 'vertices' must be integers")
            if not all(isinstance(w, (int, float)) and not isinstance(w, bool) for w in wts):
                raise DataFileError(f"{label}: 'weights' must be numbers")
            if abs(sum(wts) - 1.0) > 1e-9:
                raise DataFileError(f"{label}: weights sum to {sum(wts):g}, not 1")
        for i in idx:
            if not 0 <= i < n_vertices:
                raise DataFileError(f"{label}: vertex {i} out of range 0..{n_vertices - 1}")
        rows += [row] * len(idx)
        cols += idx
        vals += [float(w) for w in wts]
    if len(set(names)) != len(names):
        raise DataFileError(f"{where}: feature-point names are not unique")
    selector = sp.csr_matrix((vals, (rows, cols)), shape=(N_FDP, n_vertices))
    return FeaturePointSet(
        ids=expected,
        names=tuple(names),
        descriptions=tuple(descriptions),
        parts=tuple(parts),
        quality=np.array(quality),
        rbf=np.array(rbf),
        selector=selector,
        landmark68=landmark68,
        chosen=tuple(chosen),
    )


@lru_cache(maxsize=4)
def load_feature_points(path: str | None = None, n_vertices: int | None = None,
                        known_parts: tuple[str, ...] = ()) -> FeaturePointSet:
    """Load the feature-point annotation.

    Parameters
    ----------
    path : str, optional
        A feature-point TOML file; default ``generic_face/feature_points.toml``.
    n_vertices : int, optional
        Vertex count to check indices against; default the generic mesh's.
    known_parts : tuple of str
        Allowed rigid part names (default: no check).
    """
    source = Path(path) if path else generic_face_dir() / FILE_NAME
    if n_vertices is None:
        from .mesh import load_generic_mesh

        n_vertices = load_generic_mesh().n_vertices
    return parse_feature_points(load_versioned_toml(source, FORMAT), n_vertices, file_label(source), known_parts)
