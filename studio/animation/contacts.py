"""Contact handling after deformation: lids stay on their eyeballs, lips do not cross.

Muscles pull skin along the surface without knowing what lies beneath, so a
strong expression can drag eyelid skin into the eyeball or push the upper
lip past the lower one. Two cheap, vectorised responses fix that:

- eyelid skin near an eyeball is pushed radially back out to the eyeball's
  sphere (or to where it sat at rest, if that was inside);
- where the upper lip's inner contour dips below the lower one's, both lips
  are moved apart vertically by half the overlap, the correction fading out
  over a few millimetres from the contour.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..generic.appearance import sphere_centre
from .skin import edges_of

#: How far from an eyeball's surface skin is checked (mm).
EYE_SHELL_MM = 6.0
#: Over what distance from the inner lip contour a lip correction fades (mm).
LIP_FADE_MM = 6.0
#: At most this many lip corrections per frame; stop when the overlap is below LIP_DONE_MM.
LIP_PASSES = 3
LIP_DONE_MM = 0.05


def labiodental_vertices(rig) -> tuple[np.ndarray, np.ndarray]:
    """The vertices that meet on f and v, chosen on the rig's rest face.

    Returns
    -------
    edge : (e,) int
        The upper central incisors' biting edge: teeth vertices within 1 mm of
        0.5 mm above feature point 9.10, less than 6 mm from the midline.
    lower_lip : (l,) int
        Skin of the lower lip near the midline (|x| < 4 mm): between the inner
        lips' meeting line (2.2) and 1 mm below its bottom (8.2), at most 12 mm
        behind 8.2.
    """
    mesh, rest, f = rig.mesh, rig.rest, rig.fdps
    at = f.selector[[f.index(i) for i in ("2.2", "8.2", "9.10")]] @ rest
    teeth = np.arange(*mesh.groups["teeth"])
    edge = teeth[(np.abs(rest[teeth, 1] - at[2, 1] - 0.5) <= 1.0) & (np.abs(rest[teeth, 0]) < 6)]
    skin = np.arange(*mesh.groups["face"])
    lower = skin[(np.abs(rest[skin, 0]) < 4) & (rest[skin, 1] < at[0, 1]) & (rest[skin, 1] > at[1, 1] - 1)
                 & (rest[skin, 2] > at[1, 2] - 12)]
    return edge, lower


class Contacts:
    """Precomputed contact data for one rest face."""

    def __init__(self, rig, follower_groups=()):
        mesh, rest, f = rig.mesh, rig.rest, rig.fdps
        self.eyes = []
        # skin and the thin layers that follow it over the eye (occlusion
        # shell, tear film, lashes)
        skin = mesh.group_indices(("face", "eye_socket_left", "eye_socket_right") + tuple(follower_groups))
        for side in ("left", "right"):
            # every 8th sclera vertex: its least-squares sphere moves rigidly with the eyeball
            ball = np.arange(*mesh.groups[f"sclera_{side}"])[::8]
            shell = rest[ball]
            c = sphere_centre(shell)
            radius = float(np.median(np.linalg.norm(shell - c, axis=1)))
            d = np.linalg.norm(rest[skin] - c, axis=1)
            near = skin[d < radius + EYE_SHELL_MM]
            rest_d = np.linalg.norm(rest[near] - c, axis=1)
            self.eyes.append((near, np.minimum(rest_d, radius), ball))
        # inner lip contours (mesh-edge paths through the inner lip feature points)
        face = np.arange(*mesh.groups["face"])
        tris = mesh.triangles[np.isin(mesh.triangles, face).all(axis=1)]
        e = edges_of(tris)
        w = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
        n = mesh.n_vertices
        graph = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
        vert = lambda pid: int(f.selector[f.index(pid)].indices[0])  # noqa: E731

        def chain(stops):
            out = [stops[0]]
            for a, b in zip(stops[:-1], stops[1:]):
                _, pred = dijkstra(graph, indices=a, return_predecessors=True)
                path = [b]
                while path[-1] != a:
                    path.append(pred[path[-1]])
                out += path[::-1][1:]
            return np.array(out)

        self.upper = chain([vert(p) for p in ("2.5", "2.7", "2.2", "2.6", "2.4")])
        self.lower = chain([vert(p) for p in ("2.5", "2.9", "2.3", "2.8", "2.4")])
        lips = mesh.group_indices(("face", "mouth_socket"))
        jaw = rig.scan.jaw
        self.lip_sets = []
        for contour, side_mask in ((self.upper, jaw[lips] < 0.5), (self.lower, jaw[lips] >= 0.5)):
            cand = lips[side_mask]
            dist, nearest = cKDTree(rest[contour]).query(rest[cand])
            keep = dist < LIP_FADE_MM
            fade = 0.5 * (1 + np.cos(np.pi * dist[keep] / LIP_FADE_MM))
            self.lip_sets.append((cand[keep], nearest[keep], fade))
        # where a contour sample lay beyond the other contour at rest, touching is its baseline
        self.rest_gap = np.nan_to_num(self._gap(rest), nan=0.0)

    def _gap(self, v: np.ndarray) -> np.ndarray:
        """Upper minus lower contour height at each upper-contour vertex's x (nan outside)."""
        lx, ly = v[self.lower, 0], v[self.lower, 1]
        o = np.argsort(lx)
        lx, ly = lx[o], ly[o]
        ux = v[self.upper, 0]
        inside = (ux > lx[0]) & (ux < lx[-1])
        return np.where(inside, v[self.upper, 1] - np.interp(ux, lx, ly), np.nan)

    def resolve(self, v: np.ndarray) -> np.ndarray:
        """Apply both contact responses to deformed vertices (in place, and returned)."""
        for near, min_d, ball in self.eyes:
            c = sphere_centre(v[ball])  # the eyeball may have turned or moved
            rel = v[near] - c
            d = np.linalg.norm(rel, axis=1)
            push = d < min_d
            if push.any():
                idx = near[push]
                v[idx] = c + rel[push] * (min_d[push] / np.maximum(d[push], 1e-9))[:, None]
        for _ in range(LIP_PASSES):  # contours are sampled at different x: a pass or two more
            gap = self._gap(v)
            overlap = np.nan_to_num(np.maximum(np.minimum(self.rest_gap, 0.0) - gap, 0.0))
            if overlap.max() < LIP_DONE_MM:
                break
            # overlap per upper-contour sample; the lower contour borrows the nearest sample's
            lower_overlap = overlap[cKDTree(v[self.upper][:, :1]).query(v[self.lower][:, :1])[1]]
            for (idx, nearest, fade), amount, sign in ((self.lip_sets[0], overlap, 1.0),
                                                       (self.lip_sets[1], lower_overlap, -1.0)):
                v[idx, 1] += sign * 0.5 * amount[nearest] * fade
        return v
