"""The skin as a particle-spring sheet.

Particles are the deformable vertices, springs the mesh edges. Muscles set a
displacement on the skin they pull; the sheet then settles: the relaxed
displacement ``u`` minimises

    sum over springs (u_i - u_j)^2  +  k * sum over vertices m_i |u_i - d_i|^2

with ``d`` the muscles' displacement, ``m`` their strength there (0..1) and
bony points fixed (u = 0). The normal equations ``(L + k M) u = k M d`` are
factorised once per face (sparse LU); relaxing any displacement is then one
back-substitution, and since it is linear the rig relaxes each muscle's unit
field once and mixes the results.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from ..base.errors import CalibrationError

#: Skin relaxation: weight of the muscles' own displacement against the
#: springs (a vertex has about six springs of weight 1).
SKIN_DATA_WEIGHT = 8.0


def edges_of(triangles: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle list: (E, 2), sorted (low index first, rows in order)."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    e = np.sort(e, axis=1)
    if not len(e):
        return e
    # one integer per edge: a 1-D unique is ten times faster than unique(axis=0), same order
    n = int(e.max()) + 1
    code = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([code // n, code % n], axis=1).astype(triangles.dtype)


class SkinSheet:
    """Pre-factorised spring relaxation on a set of free vertices.

    Parameters
    ----------
    n_vertices : int
    triangles : (T, 3) int
        Triangles of the deformable skin (their edges are the springs).
    free : (V,) bool
        Vertices that move (the rest are fixed bone, rigid parts, or not skin).
    strength : (V,) float
        Where muscles act, 0..1.
    data_weight : float
        ``k`` above: how firmly muscle-driven skin keeps the muscles' displacement.
    """

    def __init__(self, n_vertices: int, triangles: np.ndarray, free: np.ndarray, strength: np.ndarray,
                 data_weight: float = SKIN_DATA_WEIGHT):
        e = edges_of(triangles)
        e = e[free[e[:, 0]] | free[e[:, 1]]]
        adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                            shape=(n_vertices, n_vertices)).tocsr()
        adj.data[:] = 1.0
        lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
        self.free = np.flatnonzero(free)
        self.data = data_weight * np.asarray(strength, dtype=np.float64)[self.free]
        system = lap[self.free][:, self.free] + sp.diags(self.data)
        try:
            self._lu = splu(system.tocsc())
        except RuntimeError as exc:
            raise CalibrationError(f"skin spring system cannot be factorised: {exc}") from None

    def relax(self, displacement: np.ndarray) -> np.ndarray:
        """Relaxed displacement of the sheet.

        Parameters
        ----------
        displacement : (V, 3) or (k, V, 3) float
            Muscle displacement ``d``.

        Returns
        -------
        Same shape: ``u``, zero off the free vertices.
        """
        d = np.asarray(displacement, dtype=np.float64)
        batch = d if d.ndim == 3 else d[None]
        k, n = batch.shape[0], batch.shape[1]
        rhs = (self.data[:, None, None] * np.moveaxis(batch[:, self.free, :], 0, 1)).reshape(len(self.free), -1)
        sol = self._lu.solve(rhs).reshape(len(self.free), k, 3)
        out = np.zeros((k, n, 3))
        out[:, self.free, :] = np.moveaxis(sol, 1, 0)
        return out if d.ndim == 3 else out[0]


def follow_map(rest: np.ndarray, followers: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """For each follower vertex, the nearest anchor vertex (rest positions)."""
    tree = cKDTree(rest[anchors])
    _, k = tree.query(rest[followers])
    return anchors[k]
