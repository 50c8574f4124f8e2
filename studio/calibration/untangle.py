"""Removal of folded (flipped) triangles after deformation.

A triangle is flipped when its normal points against the generic face's. The
ICT identity space itself turns a few sub-millimetre triangles over in the
creases (eyelid margins, eye corners, mouth corners) of most identities:
under 1 mm^2 of mostly hidden surface per head, but an inverted triangle
shades wrongly and upsets simulation, so the studio's faces are fold-free.

Around each fold the displacement field (deformed minus generic) is replaced
by a Gaussian-smoothed copy of itself: triangles much smaller than the
smoothing radius then move almost as one piece and cannot be turned over.
The smoothed field is corrected to agree exactly with fixed vertices (feature
points, rigid parts) nearby, and blended in with a Gaussian weight centred on
the fold. Where a fold survives, the radius doubles and the step repeats.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

#: Unfolding of flipped triangles: the smoothing radii (mm) tried in turn
#: around each fold.
UNTANGLE_RADII_MM = (0.75, 1.5, 3.0, 6.0)
#: The radii when the feature points may give way too (the calibration's first
#: fallback): wider, since the folds are then where feature points crowd or
#: cross. An identikit face with its closed lips squashed to 5.5 mm kept 10
#: folds up to 6 mm and none at 12 mm, its inner-lip points giving way 2.6 mm
#: (blending to the generic face instead gave way 15 mm).
LOOSE_UNTANGLE_RADII_MM = (0.75, 1.5, 3.0, 6.0, 9.0, 12.0)
#: Where even that leaves folds and a fold-free version of the face exists (a
#: caricature's source), the mesh blends back to it around each fold: a
#: Gaussian of this radius (mm), halfway per round, at most this many rounds.
RELAX_SIGMA_MM = 4.0
RELAX_ITERATIONS = 30


def triangle_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unnormalised normals (twice the area) of triangles: (T, 3)."""
    a, b, c = vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]
    return np.cross(b - a, c - a)


def flipped_triangles(vertices: np.ndarray, reference: np.ndarray | None, triangles: np.ndarray,
                      reference_normals: np.ndarray | None = None) -> np.ndarray:
    """Indices of triangles whose normal points against the reference mesh's.

    Parameters
    ----------
    vertices : (V, 3) float
    reference : (V, 3) float or None
        Needed unless ``reference_normals`` is given.
    triangles : (T, 3) int
    reference_normals : (T, 3) float, optional
        Precomputed ``triangle_normals(reference, triangles)``.
    """
    if reference_normals is None:
        reference_normals = triangle_normals(reference, triangles)
    dots = np.einsum("ij,ij->i", triangle_normals(vertices, triangles), reference_normals)
    return np.flatnonzero(dots < 0)


def _kernel(tree: cKDTree, points: np.ndarray, radius: float) -> sp.csr_matrix:
    """Row-normalised Gaussian weights (sigma = radius / 3) from points to the tree's points."""
    near = cKDTree(points).sparse_distance_matrix(tree, radius, output_type="coo_matrix")
    sigma2 = (radius / 3.0) ** 2
    w = np.exp(-0.5 * near.data ** 2 / sigma2)
    # sparse_distance_matrix drops exact zeros (a point and itself): add them back
    k = sp.coo_matrix((w, (near.row, near.col)), shape=near.shape).tocsr()
    return k


class Untangler:
    """Fold removal for a fixed topology.

    Parameters
    ----------
    n_vertices : int
    triangles : (T, 3) int
        The triangles to keep unfolded.
    fixed : (V,) bool
        Vertices whose displacement is kept exactly.
    generic : (V, 3) float
        The generic (unfolded) mesh.
    """

    def __init__(self, n_vertices: int, triangles: np.ndarray, fixed: np.ndarray, generic: np.ndarray):
        self.triangles = triangles
        self.fixed = fixed
        self.generic = generic
        # float32 is ample for the sign test and halves the memory traffic
        self.generic_normals = triangle_normals(generic, triangles).astype(np.float32)
        self.tree = cKDTree(generic)
        incident = sp.csr_matrix((np.ones(triangles.size), (triangles.ravel(), np.repeat(np.arange(len(triangles)), 3))),
                                 shape=(n_vertices, len(triangles)))
        self.incident = incident  # vertex -> triangles

    def __call__(self, vertices: np.ndarray, rotation: np.ndarray | None = None,
                 translation: np.ndarray | None = None,
                 radii: tuple[float, ...] = UNTANGLE_RADII_MM) -> tuple[np.ndarray, int]:
        """Unfold a deformed mesh.

        Parameters
        ----------
        vertices : (V, 3) float
            Deformed mesh.
        rotation, translation : (3, 3), (3,) float, optional
            Pose of the deformed mesh: it is compared with the generic face
            moved by it (default: no motion).
        radii : tuple of float
            Smoothing radii tried in turn (mm).

        Returns
        -------
        vertices : (V, 3) float
        remaining : int
            Flipped triangles left (0 when all were undone).
        """
        rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        trans = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
        moved = not (np.array_equal(rot, np.eye(3)) and not trans.any())
        normals = self.generic_normals @ rot.T if moved else self.generic_normals
        tris = self.triangles
        bad = flipped_triangles(np.asarray(vertices, dtype=np.float32), None, tris, normals)
        if not len(bad):
            return vertices, 0
        g = self.generic
        changed = []
        # displacement in the generic frame, so the smoothing is pose-free
        vertices = np.asarray(vertices, dtype=np.float64)
        disp = ((vertices - trans) @ rot if moved else vertices) - g

        def posed(idx):
            local = g[idx] + disp[idx]
            return local @ rot.T + trans if moved else local
        for radius in radii:
            seeds = np.unique(tris[bad].ravel())
            # vertices the correction may reach, and the sources it averages
            reach = np.unique(np.concatenate(self.tree.query_ball_point(g[seeds], 2.0 * radius)))
            sources = np.unique(np.concatenate(self.tree.query_ball_point(g[reach], radius)))
            src_tree = cKDTree(g[sources])
            kern = _kernel(src_tree, g[reach], radius)
            kern = kern + sp.csr_matrix((np.ones(len(reach)), (np.arange(len(reach)), np.searchsorted(sources, reach))),
                                        shape=kern.shape)
            kern = sp.diags(1.0 / np.asarray(kern.sum(axis=1)).ravel()) @ kern
            smooth = kern @ disp[sources]
            # agree exactly with fixed vertices near the fold
            fixed_near = reach[self.fixed[reach]]
            if len(fixed_near):
                at_fixed = disp[fixed_near] - smooth[np.searchsorted(reach, fixed_near)]
                pull = _kernel(cKDTree(g[fixed_near]), g[reach], 2.0 * radius)
                pull = pull + sp.csr_matrix((np.ones(len(fixed_near)),
                                             (np.searchsorted(reach, fixed_near), np.arange(len(fixed_near)))),
                                            shape=pull.shape)
                total = np.asarray(pull.sum(axis=1)).ravel()
                share = sp.diags(1.0 / np.maximum(total, 1.0)) @ pull
                smooth = smooth + share @ at_fixed
            # blend weight: 1 on the fold, Gaussian fall-off over 2 radii
            d, _ = cKDTree(g[seeds]).query(g[reach])
            weight = np.exp(-0.5 * (d / (0.7 * radius)) ** 2)[:, None]
            move = ~self.fixed[reach]
            disp[reach[move]] = (1 - weight[move]) * disp[reach[move]] + weight[move] * smooth[move]
            changed.append(reach[move])
            touched = np.unique(self.incident[reach].indices)
            corners = np.unique(tris[touched])
            local = np.zeros_like(disp)
            local[corners] = posed(corners)
            bad = touched[flipped_triangles(local, None, tris[touched], normals[touched])]
            if not len(bad):
                break
        out = vertices.copy()
        changed = np.unique(np.concatenate(changed))
        out[changed] = posed(changed)
        if len(bad):
            return out, int(len(flipped_triangles(out, None, tris, normals)))
        return out, 0


def relax_towards(vertices: np.ndarray, reference: np.ndarray, triangles: np.ndarray, normals: np.ndarray,
                  generic: np.ndarray, sigma_mm: float = RELAX_SIGMA_MM, iterations: int = RELAX_ITERATIONS
                  ) -> tuple[np.ndarray, int]:
    """Blend a folded mesh back towards a fold-free one, only around the folds.

    For meshes the untangler cannot unfold because their feature points
    themselves cross (a caricature exaggerating thin lids or a closed mouth):
    each round, the vertices near a flipped triangle (a Gaussian of
    ``sigma_mm`` over the generic face) move halfway back to ``reference``,
    until nothing is flipped. ``reference`` itself being fold-free, this ends.

    Parameters
    ----------
    vertices, reference : (V, 3) float
        The folded mesh and a fold-free one of the same face (same frame).
    triangles : (T, 3) int
    normals : (T, 3) float
        The generic face's triangle normals in that frame.
    generic : (V, 3) float
        The generic mesh (distances are measured on it).

    Returns
    -------
    vertices : (V, 3) float
    remaining : int
        Flipped triangles left after ``iterations`` rounds (normally 0).
    """
    v = np.asarray(vertices, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    alpha = np.ones(len(v))
    out = v
    for _ in range(iterations):
        out = ref + alpha[:, None] * (v - ref)
        bad = flipped_triangles(out.astype(np.float32), None, triangles, normals)
        if not len(bad):
            return out, 0
        seeds = np.unique(triangles[bad].ravel())
        d, _ = cKDTree(generic[seeds]).query(generic, distance_upper_bound=3.0 * sigma_mm)
        alpha *= 1.0 - 0.5 * np.exp(-0.5 * (np.minimum(d, 1e9) / sigma_mm) ** 2)
    return out, int(len(flipped_triangles(out.astype(np.float32), None, triangles, normals)))
