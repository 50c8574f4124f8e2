"""Collision checks on animated faces (sampled vertices).

- lips: along the mouth, the upper lip's inner contour must stay on or above
  the lower lip's (they may touch, not cross);
- eyelids: the upper lid margin must stay on or above the lower one, and lid
  vertices must not sink into their eyeball;
- teeth: with the lips closed, the upper incisors stay behind the lips.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..generic.appearance import sphere_centre
from .rig import SIDES, FaceRig

#: Allowed overlap, mm (the ICT lips touch at rest).
CONTACT_TOLERANCE_MM = 0.3


@dataclass
class CollisionReport:
    lips_crossing_mm: float = 0.0  #: how far the upper lip's inner contour dips below the lower's
    lids_crossing_mm: float = 0.0  #: how far the upper lid margin dips below the lower
    lid_into_eyeball_mm: float = 0.0  #: deepest lid vertex inside its eyeball
    teeth_in_front_mm: float = 0.0  #: incisors ahead of closed lips
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


class CollisionChecker:
    """Sampled-vertex collision tests for one rig."""

    def __init__(self, rig: FaceRig):
        self.rig = rig
        f = rig.fdps
        mesh = rig.mesh
        face = np.arange(*mesh.groups["face"])
        tris = mesh.triangles[np.isin(mesh.triangles, face).all(axis=1)]
        e = np.unique(np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1), axis=0)
        w = np.linalg.norm(rig.rest[e[:, 0]] - rig.rest[e[:, 1]], axis=1)
        n = mesh.n_vertices
        self.graph = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                                   shape=(n, n)).tocsr()
        v = lambda pid: int(f.selector[f.index(pid)].indices[0])  # noqa: E731
        self.upper_lip = self._chain([v(p) for p in ("2.5", "2.7", "2.2", "2.6", "2.4")])
        self.lower_lip = self._chain([v(p) for p in ("2.5", "2.9", "2.3", "2.8", "2.4")])
        self.lids = []
        for s, (up, low, inner, outer) in enumerate((("3.1", "3.3", "3.11", "3.7"), ("3.2", "3.4", "3.8", "3.12"))):
            upper = self._chain([v(inner), v(up), v(outer)])
            lower = self._chain([v(inner), v(low), v(outer)])
            self.lids.append((upper, lower))
        self.lid_skin = [np.flatnonzero((rig.scan.upper_lid[s] > 0.05) | (rig.scan.lower_lid[s] > 0.05))
                         for s in range(2)]

    def _chain(self, stops: list[int]) -> np.ndarray:
        out = [stops[0]]
        for a, b in zip(stops[:-1], stops[1:]):
            _, pred = dijkstra(self.graph, indices=a, return_predecessors=True)
            path = [b]
            while path[-1] != a:
                path.append(pred[path[-1]])
            out += path[::-1][1:]
        return np.array(out)

    @cached_property
    def _eyes(self):
        mesh = self.rig.mesh
        out = []
        for s, side in enumerate(SIDES):
            shell = self.rig.rest[mesh.group_slice(f"sclera_{side}")]
            c = sphere_centre(shell)
            radius = float(np.median(np.linalg.norm(shell - c, axis=1)))
            rest_d = np.linalg.norm(self.rig.rest[self.lid_skin[s]] - c, axis=1)
            out.append((c, radius, rest_d))
        return out

    @staticmethod
    def _dips(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
        """Per upper-curve vertex: how far it lies below the lower curve (y at its x)."""
        lx, ly = lower[:, 0], lower[:, 1]
        o = np.argsort(lx)
        lx, ly = lx[o], ly[o]
        inside = (upper[:, 0] > lx[0]) & (upper[:, 0] < lx[-1])
        return np.where(inside, np.interp(upper[:, 0], lx, ly) - upper[:, 1], -np.inf)

    def _crossing(self, upper_idx: np.ndarray, lower_idx: np.ndarray, v: np.ndarray) -> float:
        """Largest new crossing of two contours (beyond any touching at rest)."""
        now = self._dips(v[upper_idx], v[lower_idx])
        rest = self._dips(self.rig.rest[upper_idx], self.rig.rest[lower_idx])
        extra = now - np.maximum(rest, 0.0)
        extra = extra[np.isfinite(extra)]
        return float(max(extra.max(), 0.0)) if len(extra) else 0.0

    def check(self, vertices: np.ndarray, lips_closed: bool = False) -> CollisionReport:
        """Collision report of a deformed face (same topology)."""
        v = np.asarray(vertices, dtype=np.float64)
        rep = CollisionReport()
        rep.lips_crossing_mm = self._crossing(self.upper_lip, self.lower_lip, v)
        dips, depth = [], []
        for s, (up, low) in enumerate(self.lids):
            dips.append(self._crossing(up, low, v))
            ball = np.r_[self.rig.mesh.group_slice(f"sclera_{SIDES[s]}")]
            # the eyeball may have turned or moved: its fitted sphere moves with it
            _, radius, rest_d = self._eyes[s]
            c = sphere_centre(v[ball])
            d = np.linalg.norm(v[self.lid_skin[s]] - c, axis=1)
            # how much deeper than at rest a lid vertex lies inside the eyeball's sphere
            deeper = np.maximum(radius - d, 0.0) - np.maximum(radius - rest_d, 0.0)
            depth.append(float(max(deeper.max(), 0.0)))
        rep.lids_crossing_mm = max(dips)
        rep.lid_into_eyeball_mm = max(depth)
        if lips_closed:
            f = self.rig.fdps
            p = f.positions(v)
            teeth_z = max(p[f.index("9.10"), 2], p[f.index("9.8"), 2])
            lips_z = min(p[f.index("2.2"), 2], p[f.index("8.1"), 2])
            rep.teeth_in_front_mm = float(max(teeth_z - lips_z, 0.0))
        tol = CONTACT_TOLERANCE_MM
        for name, value in (("lips cross", rep.lips_crossing_mm), ("eyelids cross", rep.lids_crossing_mm),
                            ("eyelid inside the eyeball", rep.lid_into_eyeball_mm),
                            ("teeth in front of the lips", rep.teeth_in_front_mm)):
            if value > tol:
                rep.problems.append(f"{name} by {value:.2f} mm")
        return rep
