"""The table from a detector's dense landmarks to the 68-point scheme
(``generic_face/landmarks_mediapipe.toml``)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..base.errors import DataFileError
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, require, table
from ..base.paths import generic_face_dir

MEDIAPIPE_FILE = "landmarks_mediapipe.toml"
N_DENSE = 478  #: MediaPipe Face Mesh points with the refined irises
#: The kind of ``generic_face/landmarks_mediapipe.toml`` (written by
#: scripts/derive_mediapipe_map.py).
FORMAT = DataFormat("face-studio-landmark-map", 1, "a dense-to-68-point landmark map", table(
    point=entries("index", "mediapipe", "weights", "error")))


@dataclass(frozen=True)
class LandmarkMap:
    """Each of the 68 points as a weighted mean of dense points.

    Attributes
    ----------
    indices : (68, k) int
        Dense point indices (0-based); unused slots repeat the first.
    weights : (68, k) float
        Summing to 1 per row.
    """

    indices: np.ndarray
    weights: np.ndarray

    def apply(self, dense: np.ndarray) -> np.ndarray:
        """(n_dense, 2) detector points -> (68, 2)."""
        return (dense[self.indices] * self.weights[..., None]).sum(axis=1)


@lru_cache(maxsize=1)
def load_mediapipe_map() -> LandmarkMap:
    path = generic_face_dir() / MEDIAPIPE_FILE
    doc = load_versioned_toml(path, FORMAT)
    name = file_label(path)
    rows = doc.get("point")
    if not isinstance(rows, list) or len(rows) != 68:
        raise DataFileError(f"{name}: needs 68 [[point]] tables")
    k = max(len(require(r, "mediapipe", list, f"{name}: point")) for r in rows)
    indices = np.zeros((68, k), dtype=np.int64)
    weights = np.zeros((68, k))
    for n, row in enumerate(rows):
        where = f"{name}: point #{n + 1}"
        if require(row, "index", int, where) != n:
            raise DataFileError(f"{where}: points must be listed in order 0..67")
        idx = require(row, "mediapipe", list, where)
        w = require(row, "weights", list, where)
        if (not idx or len(idx) != len(w) or not all(isinstance(i, int) and 0 <= i < N_DENSE for i in idx)
                or not all(isinstance(x, (int, float)) and x >= 0 for x in w) or abs(sum(w) - 1) > 1e-6):
            raise DataFileError(f"{where}: needs mediapipe indices in 0..{N_DENSE - 1} and weights summing to 1")
        indices[n] = idx + [idx[0]] * (k - len(idx))
        weights[n, :len(w)] = w
    return LandmarkMap(indices, weights)
