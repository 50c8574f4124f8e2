"""Skin kept clear of the rigid parts (eyeballs; teeth, gums and tongue).

Stage (a) of the calibration scales the eyes and the mouth interior with the
ICT identity modes, and the RBF of stage (b) bends them; the studio then puts
the generic, anatomically constant eyeballs and teeth back as rigid bodies
(:func:`.rigid.place_rigid_parts`). The skin around was shaped for the scaled
parts: on ordinary faces that makes no visible difference, but on extreme
faces and strong caricatures the identity fit shrinks the eyes (by a third at
factor 2) and the lids, cheeks and upper lip end up millimetres inside the
eyeball or behind the gums, which then show through the skin.

**Measure.** Each checked skin vertex (within ``CLEARANCE_BAND_MM`` of a part
on the generic face, facing away from it: the outer skin over the part) has a
*height* over the part, ``h = (s - q) . n_q``, with ``q`` the nearest vertex
of the part's outer surface and ``n_q`` its outward normal, measured in the
part's own frame (the part is rigid); skin more than ``CLEARANCE_OFFSET_MM``
to the side of ``n_q`` is beside the part, not over it. It must keep ``h >= floor =
min(h0 - CLEARANCE_CONTACT_MM, CLEARANCE_FLOOR_MM)``, ``h0`` its height on
the generic face: skin over a part keeps a little tissue over it, skin lying
on it (the lid margins, the eye corners) may press in a little, as the ICT
identities' own lids do. ``floor - h`` is the vertex's *depth*
(:meth:`Clearance.depths`, :meth:`Clearance.measure`).

**Correction.** Vertices below their floor are pushed along the part's
normal up to ``min(h0, CLEARANCE_MM)``; the pushes are spread over the skin
around as one smooth displacement field (:meth:`Clearance.field`), so a
penetrating patch bulges out as one piece rather than vertex by vertex,
which folds the triangles between pushed and unpushed vertices. The field's
magnitude is the upper envelope of a Gaussian per push, of radius
``max(CLEARANCE_SIGMA_MM, CLEARANCE_SPREAD * push)``, so each pushed vertex
moves at least as far as it must and the slope stays bounded however deep
the skin was; its direction is the weighted mean of the pushes. Distances are
measured on the generic face (the field is pose-free). Where the part's
normals differ over a patch the field leaves some depth; the step repeats on
what is left (and on the vertices it moved that are still below their goal),
at most ``CLEARANCE_ITERATIONS`` times. The rigid parts stay where their
feature points put them; skin feature points inside a part (an FDP set the
generic eyeball or teeth cannot fit) give way. Faces without penetration are
returned unchanged, and cheaply: skin that has not moved far enough relative to
a part to reach it is not looked up.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..generic.mesh import GenericMesh, vertex_normals
from .rigid import RigidPart, kabsch

log = logging.getLogger(__name__)

#: Skin over the rigid parts. The generic
#: eyeballs and teeth, put back rigidly, can be larger than the eyes and mouth
#: the identity fit shaped the lids, cheeks and lips for (a third smaller at
#: caricature factor 2), so skin may end up inside them and they show through.
#: Skin within BAND (mm) of a part on the generic face and facing away from it
#: is checked: normals' cosine above FACING, the outer skin over the part,
#: not the lids' and lips' inner sides, which lie on the eyeballs and teeth
#: unseen, nor the rims of the lids and lips (at 0.3 the lips' seam of
#: database face 42 counted, where the teeth show through the parted lips).
CLEARANCE_BAND_MM = 25.0
CLEARANCE_FACING = 0.5
#: Skin is over (or under) a part where it lies within OFFSET (mm) of the
#: normal at its nearest part vertex; farther to the side (past the gums'
#: edge, under the jaw) its height over the part means nothing. The band is
#: wide because a caricature's skin slides far over the parts (a cheek 17 mm
#: from the gums on the generic face lies on them at factor 2).
CLEARANCE_OFFSET_MM = 3.0
#: Each checked vertex must keep a height over the part of at least
#: min(h0 - CONTACT, FLOOR), h0 its height on the generic face: skin over a
#: part keeps FLOOR (mm) of tissue (at 0 the part shows through, in flecks
#: between the vertices); skin lying on it (the lid margins and eye corners,
#: h0 < CONTACT + FLOOR) may press in by up to CONTACT below its rest height,
#: as the ICT identities themselves do by up to 1.7 mm. None of the 100
#: database and 100 random faces the tests use breaks this (the closest keeps
#: 0.09 mm more); caricatures at factor 2 do, by up to 10 mm.
CLEARANCE_CONTACT_MM = 2.0
CLEARANCE_FLOOR_MM = 0.15
#: A vertex below its floor is pushed up to min(h0, CLEARANCE_MM); once the
#: correction moves a vertex, it is pushed until within DONE (mm) of that.
CLEARANCE_MM = 0.5
CLEARANCE_DONE_MM = 0.05
#: A vertex's height over a part changes by at most how far it moved relative
#: to the part; skin that stays more than SCREEN (mm) above its goal by that
#: bound is not looked up (the margin covers the discrete surface's error).
CLEARANCE_SCREEN_MM = 0.5
#: The pushes are spread over the skin around as a smooth field: Gaussians of
#: radius max(SIGMA, SPREAD x the push) (mm), so the field's slope stays
#: below 0.61 / SPREAD whatever the push (steeper fields fold the already
#: squeezed triangles of a caricature); at most ITERATIONS rounds.
CLEARANCE_SIGMA_MM = 4.0
CLEARANCE_SPREAD = 1.5
CLEARANCE_ITERATIONS = 12

#: Groups of the generic mesh whose vertices are checked against the parts:
#: the outer skin (the lids, cheeks, nose and lips are in it).
CHECKED_GROUPS = ("face",)
#: Vertices of a part used to find its rigid motion (it is rigid: a spread-out
#: sample is as good as all of them, and cheaper).
MOTION_SAMPLE = 64


@dataclass(frozen=True)
class Penetration:
    """How deep skin lies inside the rigid parts (see the module docs).

    Attributes
    ----------
    names : tuple of str
        The parts, ``P`` of them.
    depth_mm : (P,) float
        Deepest checked skin vertex below its floor, per part (mm; 0 when none is).
    count : (P,) int
        Checked skin vertices below their floor, per part.
    """

    names: tuple[str, ...]
    depth_mm: np.ndarray
    count: np.ndarray

    @property
    def max_depth_mm(self) -> float:
        """Deepest skin vertex over all parts (mm)."""
        return float(self.depth_mm.max(initial=0.0))

    @property
    def total(self) -> int:
        """Skin vertices below their floor over all parts."""
        return int(self.count.sum())

    def __getitem__(self, name: str) -> float:
        """Depth (mm) for one part by name."""
        return float(self.depth_mm[self.names.index(name)])


@dataclass(frozen=True)
class _PartShell:
    """Precomputed data of one part: its outer surface at rest and the skin over it."""

    name: str
    sample: np.ndarray  #: (n,) vertices of the part that give its rigid motion
    outer: np.ndarray  #: (m,) vertices of its outer surface
    outer_normals: np.ndarray  #: (m, 3) their outward normals at rest
    tree: cKDTree  #: over the outer surface at rest
    skin: np.ndarray  #: (k,) checked skin vertices
    rest_nearest: np.ndarray  #: (k,) index into ``outer`` of each one's nearest at rest
    rest_height: np.ndarray  #: (k,) each one's height h0 over the part at rest (mm)
    floor: np.ndarray  #: (k,) least height each may have (mm)
    goal: np.ndarray  #: (k,) height a pushed vertex is brought to (mm)


class Clearance:
    """Measures and removes skin inside the rigid parts, for one generic face.

    Parameters
    ----------
    mesh : GenericMesh
    parts : tuple of RigidPart
    """

    def __init__(self, mesh: GenericMesh, parts: tuple[RigidPart, ...]):
        g = mesh.vertices
        self.generic = g
        n = mesh.n_vertices
        rigid = np.zeros(n, dtype=bool)
        for p in parts:
            rigid[p.vertices] = True
        #: every non-rigid vertex may move with the skin (lashes, lid layers and sockets follow it)
        self.movable = np.flatnonzero(~rigid)
        self.movable_tree = cKDTree(g[self.movable])
        checked = mesh.group_indices(CHECKED_GROUPS)
        checked = checked[~rigid[checked]]
        tris = mesh.triangles
        skin_normals = vertex_normals(g, tris, n)
        shells = []
        for p in parts:
            normals = vertex_normals(g, tris[np.isin(tris, p.vertices).all(axis=1)], n)
            part_tree = cKDTree(g[p.vertices])
            d, _ = part_tree.query(g[checked], distance_upper_bound=CLEARANCE_BAND_MM)
            near = checked[np.isfinite(d)]
            # the outer surface: the part's vertices nearest to the skin over it (several per skin
            # vertex, so that it stays the nearest surface when the skin slides over the part)
            _, jj = part_tree.query(g[near], k=8)
            outer = np.unique(p.vertices[jj.ravel()])
            outer = outer[np.linalg.norm(normals[outer], axis=1) > 0]
            tree = cKDTree(g[outer])
            _, q = tree.query(g[near])
            h0 = np.einsum("ij,ij->i", g[near] - g[outer[q]], normals[outer[q]])
            # skin that covers the part faces away from it (not the lids' and lips' inner sides)
            covers = np.einsum("ij,ij->i", skin_normals[near], normals[outer[q]]) > CLEARANCE_FACING
            h0 = h0[covers]
            step = max(1, len(p.vertices) // MOTION_SAMPLE)
            shells.append(_PartShell(p.name, p.vertices[::step], outer, normals[outer], tree, near[covers], q[covers],
                                     h0, np.minimum(h0 - CLEARANCE_CONTACT_MM, CLEARANCE_FLOOR_MM),
                                     np.minimum(h0, CLEARANCE_MM)))
        self.shells = tuple(shells)
        self.names = tuple(s.name for s in shells)

    #: the arrays of a :class:`_PartShell` (its tree is rebuilt from ``outer``)
    _SHELL_ARRAYS = ("sample", "outer", "outer_normals", "skin", "rest_nearest", "rest_height", "floor", "goal")

    def arrays(self) -> dict[str, np.ndarray]:
        """What was precomputed from the generic face, as arrays (for the disk
        cache; :meth:`from_arrays` restores it)."""
        out = {"movable": self.movable, "names": np.array(self.names)}
        for k, shell in enumerate(self.shells):
            out.update({f"{k}.{f}": getattr(shell, f) for f in self._SHELL_ARRAYS})
        return out

    @classmethod
    def from_arrays(cls, mesh: GenericMesh, arrays: dict[str, np.ndarray]) -> "Clearance":
        """The clearance of :meth:`arrays`, for the same generic face."""
        self = cls.__new__(cls)
        g = mesh.vertices
        self.generic = g
        self.movable = arrays["movable"]
        self.movable_tree = cKDTree(g[self.movable])
        names = [str(n) for n in arrays["names"]]
        shells = []
        for k, name in enumerate(names):
            fields = {f: arrays[f"{k}.{f}"] for f in self._SHELL_ARRAYS}
            shells.append(_PartShell(name=name, tree=cKDTree(g[fields["outer"]]), **fields))
        self.shells = tuple(shells)
        self.names = tuple(names)
        return self

    def _heights(self, vertices: np.ndarray, shell: _PartShell) -> tuple[np.ndarray, np.ndarray]:
        """Heights ``h`` (k,) of one part's skin over the part, and the part's outward normals (k, 3) there.

        The skin is moved into the part's rest frame. A vertex's height
        changes by at most how far it moved relative to the part since rest
        (``slide``), so only the vertices with ``h0 - slide`` less than
        ``CLEARANCE_SCREEN_MM`` above their goal are looked up (nearest outer
        vertex now); the others, clear of the part, get that lower bound.
        Vertices more than ``CLEARANCE_OFFSET_MM`` to the side of their
        nearest part vertex's normal are beside the part: height infinity.
        """
        g = self.generic
        rot, trans = kabsch(g[shell.sample], vertices[shell.sample])
        local = (vertices[shell.skin] - trans) @ rot
        h = shell.rest_height - np.linalg.norm(local - g[shell.skin], axis=1)
        q = shell.rest_nearest.copy()
        close = np.flatnonzero(h < shell.goal + CLEARANCE_SCREEN_MM)
        if len(close):
            _, q[close] = shell.tree.query(local[close])
            r = local[close] - g[shell.outer[q[close]]]
            n = shell.outer_normals[q[close]]
            height = np.einsum("ij,ij->i", r, n)
            # skin beside the part rather than over or under it (past the gums' edge, under the jaw)
            # has no height over it: it cannot be inside
            beside = np.linalg.norm(r - height[:, None] * n, axis=1) > CLEARANCE_OFFSET_MM
            h[close] = np.where(beside, np.inf, height)
        return h, shell.outer_normals[q] @ rot.T

    def depths(self, vertices: np.ndarray) -> list[np.ndarray]:
        """Per part, how far each checked skin vertex lies below its floor (mm).

        Parameters
        ----------
        vertices : (V, 3) float
            A mesh of the generic face's topology, rigid parts placed rigidly (any pose).

        Returns
        -------
        list of (k_p,) float
            One array per part (``Clearance.shells[p].skin`` gives the
            vertices): positive below the floor, negative clear of it.
        """
        v = np.asarray(vertices, dtype=np.float64)
        return [s.floor - self._heights(v, s)[0] for s in self.shells]

    def measure(self, vertices: np.ndarray) -> Penetration:
        """How deep the skin of a calibrated mesh lies inside its rigid parts.

        Parameters
        ----------
        vertices : (V, 3) float
            A mesh of the generic face's topology, rigid parts placed rigidly (any pose).

        Returns
        -------
        Penetration
        """
        depth = self.depths(vertices)
        return Penetration(self.names, np.array([max(float(d.max(initial=0.0)), 0.0) for d in depth]),
                           np.array([int((d > 0).sum()) for d in depth]))

    def _pushes(self, v: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Skin vertices to push (n,), the push (n, 3) each needs, and the deepest depth (mm).

        A vertex is pushed when it lies below its floor, or when the correction
        already moves it (``active``) and it is below its goal height. Over
        two parts, the larger push wins.
        """
        idx, push, deepest = [], [], 0.0
        for s in self.shells:
            h, normals = self._heights(v, s)
            deepest = max(deepest, float((s.floor - h).max(initial=0.0)))
            lift = s.goal - h
            bad = (h < s.floor) | (active[s.skin] & (lift > CLEARANCE_DONE_MM))
            idx.append(s.skin[bad])
            push.append(lift[bad, None] * normals[bad])
        idx, push = np.concatenate(idx), np.concatenate(push)
        if len(np.unique(idx)) < len(idx):
            order = np.lexsort((-np.linalg.norm(push, axis=1), idx))
            idx, push = idx[order], push[order]
            first = np.r_[True, idx[1:] != idx[:-1]]
            idx, push = idx[first], push[first]
        return idx, push, deepest

    def field(self, seeds: np.ndarray, push: np.ndarray, sigma: float = CLEARANCE_SIGMA_MM,
              spread: float = CLEARANCE_SPREAD) -> tuple[np.ndarray, np.ndarray]:
        """The smooth displacement field that carries out pushes at some vertices.

        Each push ``p_i`` at vertex ``x_i`` (generic face) contributes a
        Gaussian ``g_i(x) = exp(-|x - x_i|^2 / (2 r_i^2))``, ``r_i = max(sigma,
        spread |p_i|)``, cut off at ``3 r_i``. The field is
        ``max_i(|p_i| g_i(x))`` times the unit direction of ``sum_i g_i(x) p_i``:
        at least ``|p_i|`` at every seed, smooth, and with a slope under
        ``0.61 / spread`` whatever the pushes.

        Parameters
        ----------
        seeds : (n,) int
            Vertex indices.
        push : (n, 3) float
            Displacement each seed needs (mm).
        sigma : float
            Least Gaussian radius (mm).
        spread : float
            Gaussian radius per millimetre of push.

        Returns
        -------
        reach : (r,) int
            The (non-rigid) vertices the field moves.
        displacement : (r, 3) float
        """
        g = self.generic
        size = np.linalg.norm(push, axis=1)
        radius = np.maximum(sigma, spread * size)
        hits = self.movable_tree.query_ball_point(g[seeds], 3.0 * radius)
        rows = np.repeat(np.arange(len(seeds)), [len(h) for h in hits])
        cols = np.concatenate(hits).astype(np.int64)
        d2 = ((g[seeds[rows]] - g[self.movable[cols]]) ** 2).sum(axis=1)
        reach, cols = np.unique(cols, return_inverse=True)
        weight = np.exp(-0.5 * d2 / radius[rows] ** 2)
        shape = (len(reach), len(seeds))
        envelope = sp.csr_matrix((weight * size[rows], (cols, rows)), shape=shape).max(axis=1).toarray().ravel()
        mean = sp.csr_matrix((weight, (cols, rows)), shape=shape) @ push
        norm = np.linalg.norm(mean, axis=1)
        return self.movable[reach], mean * (envelope / np.maximum(norm, 1e-12))[:, None]

    def __call__(self, vertices: np.ndarray, iterations: int = CLEARANCE_ITERATIONS) -> tuple[np.ndarray, float]:
        """Push the skin out of the rigid parts, smoothly.

        Parameters
        ----------
        vertices : (V, 3) float
            A calibrated mesh, rigid parts placed rigidly (any pose).
        iterations : int
            Most rounds of push and spread.

        Returns
        -------
        vertices : (V, 3) float
            ``vertices`` itself when no skin lies below its floor, else a
            corrected copy.
        depth : float
            The deepest skin vertex left below its floor (mm; normally 0).
        """
        out = np.asarray(vertices, dtype=np.float64)
        active = np.zeros(len(out), dtype=bool)
        seeds, push, first = self._pushes(out, active)
        if not len(seeds):
            return vertices, 0.0
        out = out.copy()
        depth = first
        for _ in range(iterations):
            reach, move = self.field(seeds, push)
            out[reach] += move
            active[reach] = True
            seeds, push, depth = self._pushes(out, active)
            if not len(seeds):
                break
        log.debug("clearance: skin up to %.2f mm below its floor over a rigid part pushed out (%.2f mm left)",
                  first, depth)
        return out, depth
