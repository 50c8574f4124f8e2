"""Fit the ICT face model to 68 image landmarks: scaled-orthographic camera,
identity and expression weights (after the bilinear single-image paper; eos
uses the same alternation).

Each iteration

1. estimates the camera from the current 3D landmarks (an affine least-squares
   camera made a scaled rotation, as in Hartley & Zisserman's "gold standard"
   affine estimate),
2. re-chooses the jaw-contour correspondences: a photo's contour landmarks
   (0-16 but the chin, 8) lie on the face's outline, which moves over the
   skin as the head turns, so each takes the nearest outline vertex on its
   side (the outline: the outermost vertices facing the camera, along rays
   from the face's centre, of a band of cheek, jaw and under-jaw skin),
3. solves identity (ridge prior, N(0, 1) weights) and expression weights
   (bounded 0..1, a small L2 prior) for that camera, by one bounded linear
   least-squares problem.

Arrays in, arrays out; pixels with y down; model millimetres with +x the
subject's left, +y up, +z out of the face.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..base.constants import PHOTO_MIN_VISIBLE
from ..base.errors import StudioError
from ..generic.mesh import GenericMesh

#: Alternations of camera, contour and shape solves.
PHOTO_FIT_ITERATIONS = 8
#: Ridge weight on the ICT identity weights (their prior is N(0, 1)), in units
#: of one landmark's noise: 1 means one SD of a mode costs as much as one
#: landmark off by its noise.
PHOTO_IDENTITY_PRIOR = 1.0
#: The fit keeps each identity weight within ±this many SD (the database's
#: and the random generator's range): a photo never makes an implausible head.
PHOTO_IDENTITY_LIMIT = 3.0
#: L2 weight on expression weights (0..1) in the same units: expressions are
#: rarer than identity variation and trade against it. Priors (1, 4), noise
#: 1.5 % and the ±4 SD bound were chosen on a small grid over the synthetic
#: test and the four annotated photos (1 % noise fits the photos closer but
#: with identity weights far outside the population).
PHOTO_EXPRESSION_PRIOR = 4.0
#: Landmark noise assumed by the fit, as a share of the outer-eye-corner distance.
PHOTO_LANDMARK_NOISE = 0.02
#: Trust in the sliding contour landmarks relative to the others: where an
#: annotator or a detector puts the outline varies most, and at full weight
#: they pushed identities to the population's edge (photos' identity norm
#: 10-14 at 1, 6-10 at 0.3, with the same reprojection error).
PHOTO_CONTOUR_WEIGHT = 0.3
#: How far below the chin (mm of the generic face) the contour band reaches:
#: under the jaw, whose lower edge is the outline of a turned or raised head.
PHOTO_CONTOUR_BELOW_CHIN_MM = 35.0
#: Angle between the rays along which the face's outline is sought (degrees).
PHOTO_CONTOUR_RAY_DEG = 1.0
#: The band's normals (which side faces the camera) are recomputed every this
#: many fit iterations (every 1, 2 or 4 gave the same benchmark errors).
PHOTO_CONTOUR_NORMALS_EVERY = 4

JAW = tuple(k for k in range(17) if k != 8)  #: sliding contour landmarks (the chin stays fixed)


class LandmarkModel:
    """The ICT model restricted to its 68 landmarks and a jaw-contour band.

    Parameters
    ----------
    mesh : GenericMesh
    identity_modes : int
        How many identity modes the fit uses (the first, largest ones).
    """

    def __init__(self, mesh: GenericMesh, identity_modes: int = 60):
        self.mesh = mesh
        self.landmarks = mesh.landmarks68.astype(np.int64)
        self.n_id = min(int(identity_modes), mesh.n_modes)
        v = mesh.vertices
        face = np.arange(*mesh.groups["face"])
        lm = v[self.landmarks]
        # the contour band: cheek and jaw skin from the eyes down to under the
        # jaw (whose lower edge is the outline of a turned or raised head),
        # outside the mouth and nose, in front of the ears (a photo's contour
        # follows cheek and jaw, not ear)
        eye_y = lm[[36, 45], 1].mean()
        chin_y = lm[8, 1]
        width = abs(lm[0, 0] - lm[16, 0])
        x, y, z = v[face].T
        front = (z > lm[[0, 16], 2].mean() - 15.0) & (np.abs(x) < 0.5 * width + 8.0)
        lateral = (np.abs(x) > 0.12 * width) | (y < chin_y - 3.0)
        band = face[front & lateral & (y < eye_y) & (y > chin_y - PHOTO_CONTOUR_BELOW_CHIN_MM)]
        self.band = band
        self.band_side = np.where(v[band, 0] >= 0, 1, -1)  # +1 the subject's left
        # the band's own triangles and edges, for its normals and outline
        local = np.full(mesh.n_vertices, -1, dtype=np.int64)
        local[band] = np.arange(len(band))
        tris = local[mesh.triangles]
        tris = tris[(tris >= 0).all(axis=1)]
        self.band_triangles = tris
        self._band_incidence = sp.csr_matrix(
            (np.ones(tris.size), (tris.ravel(), np.repeat(np.arange(len(tris)), 3))), shape=(len(band), len(tris)))

    def band_normals(self, points: np.ndarray) -> np.ndarray:
        """(B, 3) unit vertex normals of the band at its positions ``points`` (B, 3)."""
        t = self.band_triangles
        a, b, c = points[t[:, 0]], points[t[:, 1]], points[t[:, 2]]
        n = self._band_incidence @ np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    def rows(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean positions (n, 3), identity basis (n, 3, I) and expression basis (n, 3, E) of vertices."""
        ids = self.mesh.identity_deltas[: self.n_id, vertices].transpose(1, 2, 0).astype(np.float64)
        ex = self.expression_deltas[:, vertices].transpose(1, 2, 0).astype(np.float64)
        return self.mesh.vertices[vertices], np.ascontiguousarray(ids), np.ascontiguousarray(ex)

    @cached_property
    def landmark_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.rows(self.landmarks)

    @cached_property
    def band_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.rows(self.band)

    @property
    def expression_deltas(self) -> np.ndarray:
        """(E, V, 3) the mesh's expression offsets (loaded once by the mesh)."""
        return self.mesh.expression_deltas

    @cached_property
    def n_ex(self) -> int:
        return int(self.expression_deltas.shape[0])


@dataclass(frozen=True)
class PhotoFit:
    """A fitted camera, identity and expression.

    Attributes
    ----------
    scale : float
        Pixels per millimetre.
    rotation : (3, 3) float
        Model to camera (camera x right, y up, z towards the viewer).
    translation : (2,) float
        Image position (pixels, y down) of the model origin.
    identity : (M,) float
        ICT identity weights (all modes; those not fitted are 0).
    expression : (E,) float
        ICT expression weights, 0..1.
    landmarks : (68, 2) float
        The given landmarks, pixels.
    reprojected : (68, 2) float
        The fitted model's landmarks in the image, pixels.
    vertices68 : (68,) int
        The model vertex each landmark was matched to (contour ones slide).
    iterations : int
    focal_px : float or None
        Focal length of the perspective camera (None: scaled orthographic).
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    identity: np.ndarray
    expression: np.ndarray
    landmarks: np.ndarray
    reprojected: np.ndarray
    vertices68: np.ndarray
    iterations: int
    focal_px: float | None = None

    def project(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) model millimetres -> (n, 2) pixels."""
        c = _magnification(points, self.scale, self.rotation, self.focal_px)
        return _project(points, self.scale, self.rotation, self.translation, c)

    @property
    def yaw_pitch_roll_deg(self) -> tuple[float, float, float]:
        r = self.rotation
        yaw = np.degrees(np.arcsin(np.clip(r[0, 2], -1, 1)))
        pitch = np.degrees(np.arctan2(-r[1, 2], r[2, 2]))
        roll = np.degrees(np.arctan2(-r[0, 1], r[0, 0]))
        return float(yaw), float(pitch), float(roll)


def contour_matches(model: "LandmarkModel", band_pixels: np.ndarray, landmarks: np.ndarray,
                    rotation: np.ndarray, band_normals: np.ndarray) -> np.ndarray:
    """Band vertex (index into ``model.band``) for each sliding contour landmark.

    A photo's contour landmarks lie on the face's outline, which moves over
    the skin as the head turns: the cheek's side, the jaw's lower edge. The
    outline is taken as the band's outermost vertices facing the camera along
    rays from the face's centre (the mean of landmarks 27-67), one ray per
    ``PHOTO_CONTOUR_RAY_DEG``; each
    landmark takes the nearest outline vertex on its side (landmarks 0-7 are
    on the subject's right).

    Parameters
    ----------
    band_pixels : (B, 2) float
        The band's vertices in the image.
    landmarks : (68, 2) float
        Pixels; the contour ones (``JAW``) are matched.
    rotation : (3, 3) float
        Model to camera; its last row is the direction towards the camera.
    band_normals : (B, 3) float
        The band's unit normals in the model (:meth:`LandmarkModel.band_normals`).

    Returns
    -------
    (16,) int
        For ``JAW`` in order.
    """
    contour = landmarks[list(JAW)]
    seen = np.isfinite(landmarks[27:]).all(axis=1)
    centre = landmarks[27:][seen].mean(axis=0)
    facing = np.flatnonzero(band_normals @ rotation[2] > 0.0)
    if len(facing) < 2:
        facing = np.arange(len(band_pixels))
    d = band_pixels[facing] - centre
    # angles from the image direction of the model's +x, so that the rays turn with the head
    across = np.array([rotation[0, 0], -rotation[1, 0]])
    across /= max(float(np.linalg.norm(across)), 1e-12)
    u, v = d @ across, d @ np.array([-across[1], across[0]])
    ray = np.floor((np.degrees(np.arctan2(v, u)) + 180.0) / PHOTO_CONTOUR_RAY_DEG).astype(np.int64)
    radius = np.hypot(u, v)
    order = np.lexsort((-radius, ray))  # by ray, outermost first
    first = np.r_[True, ray[order][1:] != ray[order][:-1]]
    outline = facing[order[first]]
    out = np.empty(len(contour), dtype=np.int64)
    for side, rows in ((-1, slice(0, 8)), (1, slice(8, 16))):
        cand = outline[model.band_side[outline] == side]
        if not len(cand):
            cand = outline
        dist = np.linalg.norm(band_pixels[cand][None] - contour[rows][:, None], axis=2)
        out[rows] = cand[np.argmin(dist, axis=1)]
    return out


def _camera(model_points: np.ndarray, image_points: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scaled orthographic camera from 3D-2D pairs: (scale, rotation, translation)."""
    uv = np.c_[image_points[:, 0], -image_points[:, 1]]  # y up
    a = np.c_[model_points, np.ones(len(model_points))]
    try:
        p, *_ = np.linalg.lstsq(a, uv, rcond=None)  # (4, 2) affine camera
    except np.linalg.LinAlgError as exc:
        raise StudioError(f"the landmarks do not determine a camera ({exc})") from None
    m = p[:3].T  # (2, 3)
    r1, r2 = m[0], m[1]
    s = 0.5 * (np.linalg.norm(r1) + np.linalg.norm(r2))
    # nearest rotation to the stacked rows (SVD), third row by the cross product
    u, _, vt = np.linalg.svd(np.vstack([r1, r2]) / max(s, 1e-12), full_matrices=False)
    rows = u @ vt
    rot = np.vstack([rows, np.cross(rows[0], rows[1])])
    if np.linalg.det(rot) < 0:
        rot[2] *= -1
    t = uv.mean(axis=0) - s * (model_points @ rot[:2].T).mean(axis=0)
    return float(s), rot, np.array([t[0], -t[1]])


def _rigid_camera(model_points: np.ndarray, image_points: np.ndarray, first: tuple[float, np.ndarray, np.ndarray]
                  ) -> tuple[float, np.ndarray, np.ndarray]:
    """Scaled orthographic camera by least squares over a true rotation,
    started from the affine estimate ``first`` and from the head turned
    ±90° (a profile's points are nearly coplanar, where the affine estimate
    is unreliable); the best of the starts."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def residual(q):
        rot = Rotation.from_rotvec(q[:3]).as_matrix()
        return (_project(model_points, np.exp(q[3]), rot, q[4:6]) - image_points).ravel()

    s0, r0, t0 = first
    best = None
    for start in (r0, Rotation.from_euler("y", 90, degrees=True).as_matrix(),
                  Rotation.from_euler("y", -90, degrees=True).as_matrix()):
        t = image_points.mean(axis=0) - _project(model_points, s0, start, np.zeros(2)).mean(axis=0)
        q0 = np.r_[Rotation.from_matrix(start).as_rotvec(), np.log(max(s0, 1e-6)), t]
        got = least_squares(residual, q0, method="lm", max_nfev=200)
        if best is None or got.cost < best.cost:
            best = got
    q = best.x
    return float(np.exp(q[3])), Rotation.from_rotvec(q[:3]).as_matrix(), q[4:6].copy()


def fit_landmarks(model: LandmarkModel, landmarks: np.ndarray, iterations: int = PHOTO_FIT_ITERATIONS,
                  sigma_px: float | None = None, focal_px: float | None = None,
                  weights: np.ndarray | None = None, start: np.ndarray | None = None,
                  prior_mean: np.ndarray | None = None) -> PhotoFit:
    """Fit camera, identity and expression to 68 landmarks.

    Parameters
    ----------
    model : LandmarkModel
    landmarks : (68, 2) float
        Pixels, y down (iBUG 68-point order).
    iterations : int
    sigma_px : float, optional
        Landmark noise in pixels, which weighs the data against the priors;
        default ``PHOTO_LANDMARK_NOISE`` of the outer-eye-corner distance.
    focal_px : float, optional
        The camera's focal length in pixels, for a perspective camera (near
        faces look rounder); None fits a scaled orthographic camera.
    start : (M,) float, optional
        Identity weights to start from (e.g. the encoder's first estimate).
    prior_mean : (M,) float, optional
        Centre of the identity prior (default the mean face, 0).
    weights : (68,) float, optional
        Relative trust per landmark (default 1, the sliding contour
        landmarks ``PHOTO_CONTOUR_WEIGHT``).

    Returns
    -------
    PhotoFit
    """
    x = np.asarray(landmarks, dtype=np.float64)
    if x.shape != (68, 2) or not np.isfinite(x).all():
        raise StudioError(f"landmarks must be 68 finite (x, y) pairs, not shape {x.shape}")
    return fit_views(model, [FitView(x, focal_px, weights, sigma_px)], iterations, start, prior_mean)[0]


@dataclass(frozen=True)
class FitView:
    """One photo of the face for :func:`fit_views`.

    Attributes
    ----------
    landmarks : (68, 2) float
        Pixels, y down; NaN rows for points not seen (e.g. the far side of a
        profile).
    focal_px : float or None
        Perspective focal length in pixels (None: scaled orthographic).
    weights : (68,) float or None
        Relative trust per landmark (default: 1, contour ``PHOTO_CONTOUR_WEIGHT``).
    sigma_px : float or None
        Landmark noise in pixels (default ``PHOTO_LANDMARK_NOISE`` of the
        outer-eye-corner distance, seen or, when a corner is hidden, implied
        by the camera's scale).
    """

    landmarks: np.ndarray
    focal_px: float | None = None
    weights: np.ndarray | None = None
    sigma_px: float | None = None


def fit_views(model: LandmarkModel, views: list[FitView], iterations: int = PHOTO_FIT_ITERATIONS,
              start: np.ndarray | None = None, prior_mean: np.ndarray | None = None) -> list[PhotoFit]:
    """Fit one identity to one or more photos of the same person (e.g. a front
    and a profile, after Fratarcangeli et al.): a camera and expression
    weights per photo, the identity shared, so a second view pins the depth
    a single photo leaves to the prior.

    Parameters
    ----------
    views : list of FitView
        The first is the main photo.
    start, prior_mean : (M,) float, optional
        As for :func:`fit_landmarks`.

    Returns
    -------
    list of PhotoFit
        One per view, in order; all with the same identity.
    """
    n_id, n_ex, n_v = model.n_id, model.n_ex, len(views)
    band_mean, band_ids, band_ex = model.band_rows
    # flat copies for the band's per-iteration shape (one matrix-vector product each)
    band_ids_flat, band_ex_flat = band_ids.reshape(-1, band_ids.shape[2]), band_ex.reshape(-1, band_ex.shape[2])
    model_iod = float(np.linalg.norm(np.diff(model.landmark_rows[0][[36, 45]], axis=0)))
    state = [_view_state(model, v, k) for k, v in enumerate(views)]
    alpha = np.zeros(n_id) if start is None else np.asarray(start, dtype=np.float64)[:n_id].copy()
    centre = np.zeros(n_id) if prior_mean is None else np.asarray(prior_mean, dtype=np.float64)[:n_id]
    betas = [np.zeros(n_ex) for _ in views]
    # identity within the population's ±PHOTO_IDENTITY_LIMIT SD; expressions 0..1
    lo = np.r_[np.full(n_id, -PHOTO_IDENTITY_LIMIT), np.zeros(n_ex * n_v)]
    hi = np.r_[np.full(n_id, PHOTO_IDENTITY_LIMIT), np.ones(n_ex * n_v)]
    prior = np.r_[np.full(n_id, PHOTO_IDENTITY_PRIOR ** 2), np.full(n_ex * n_v, PHOTO_EXPRESSION_PRIOR ** 2)]
    bound = None  # the active bounds, carried from one iteration to the next
    for it in range(iterations):
        rows_a, rows_b = [], []
        for k, (v, st) in enumerate(zip(views, state)):
            beta = betas[k]
            x, vis, c = st["x"], st["vis"], st["c"]
            mean, ids, ex = st["mean"], st["ids"], st["ex"]
            shape = mean + ids @ alpha + ex @ beta
            s, rot, t = _camera(shape[vis], st["t"] + (x[vis] - st["t"]) / c[vis, None])
            if k:  # a second photo, often a profile: a true rotation, not the affine estimate
                s, rot, t = _rigid_camera(shape[vis], st["t"] + (x[vis] - st["t"]) / c[vis, None], (s, rot, t))
            c = st["c"] = _magnification(shape, s, rot, v.focal_px)
            st["t"] = t
            # contour: the nearest outline vertex of the band on each landmark's side
            band = band_mean + (band_ids_flat @ alpha + band_ex_flat @ beta).reshape(-1, 3)
            proj = _project(band, s, rot, t, _magnification(band, s, rot, v.focal_px))
            if it % PHOTO_CONTOUR_NORMALS_EVERY == 0:  # they turn little between iterations
                st["normals"] = model.band_normals(band)
            for n, j in zip(JAW, contour_matches(model, proj, st["x0"], rot, st["normals"])):
                st["verts"][n] = model.band[j]
                mean[n], ids[n], ex[n] = band_mean[j], band_ids[j], band_ex[j]
            sigma = v.sigma_px if v.sigma_px is not None else PHOTO_LANDMARK_NOISE * (
                st["iod"] if st["iod"] is not None else s * model_iod)
            # linear rows for identity and this view's expression, with this camera
            p2 = s * np.vstack([rot[0], -rot[1]])  # (2, 3): model -> pixel offsets
            a_id = (c[:, None, None] * np.einsum("ij,njk->nik", p2, ids)).reshape(-1, n_id)
            a_ex = (c[:, None, None] * np.einsum("ij,njk->nik", p2, ex)).reshape(-1, n_ex)
            wrow = st["wrow"] / sigma
            a = np.zeros((len(a_id), n_id + n_ex * n_v))
            a[:, :n_id] = a_id
            a[:, n_id + k * n_ex: n_id + (k + 1) * n_ex] = a_ex
            rows_a.append(a * wrow[:, None])
            rows_b.append((x - t - c[:, None] * (mean @ p2.T)).reshape(-1) * wrow)
        a, b = np.concatenate(rows_a), np.concatenate(rows_b)
        rhs = a.T @ b
        rhs[:n_id] += prior[:n_id] * centre
        sol, bound = _bounded_ridge(a.T @ a + np.diag(prior), rhs, lo, hi, bound)
        alpha = sol[:n_id]
        betas = [sol[n_id + k * n_ex: n_id + (k + 1) * n_ex] for k in range(n_v)]
    identity = np.zeros(model.mesh.n_modes)
    identity[:n_id] = alpha
    fits = []
    for v, st, beta in zip(views, state, betas):
        shape = st["mean"] + st["ids"] @ alpha + st["ex"] @ beta
        vis, c = st["vis"], st["c"]
        s, rot, t = _camera(shape[vis], st["t"] + (st["x"][vis] - st["t"]) / c[vis, None])
        if fits:
            s, rot, t = _rigid_camera(shape[vis], st["t"] + (st["x"][vis] - st["t"]) / c[vis, None], (s, rot, t))
        c = _magnification(shape, s, rot, v.focal_px)
        fits.append(PhotoFit(s, rot, t, identity.copy(), beta, st["x0"], _project(shape, s, rot, t, c), st["verts"],
                             iterations, None if v.focal_px is None else float(v.focal_px)))
    return fits


def _view_state(model: LandmarkModel, view: FitView, k: int) -> dict:
    """Per-view arrays of :func:`fit_views`, checked."""
    name = "landmarks" if k == 0 else f"view {k}: landmarks"
    x0 = np.asarray(view.landmarks, dtype=np.float64)
    if x0.shape != (68, 2) or np.isinf(x0).any():
        raise StudioError(f"{name} must be 68 (x, y) pairs (NaN for points not seen), not shape {x0.shape}")
    vis = np.isfinite(x0).all(axis=1)
    if vis.sum() < PHOTO_MIN_VISIBLE:
        raise StudioError(f"{name}: {int(vis.sum())} points seen; a fit needs at least {PHOTO_MIN_VISIBLE}")
    iod = float(np.linalg.norm(x0[36] - x0[45])) if vis[36] and vis[45] else None
    if iod is not None and iod < 2.0:
        raise StudioError(f"{name}: the eye corners coincide: not a face")
    if view.weights is None:
        w = np.ones(68)
        w[list(JAW)] = PHOTO_CONTOUR_WEIGHT
    else:
        w = np.asarray(view.weights, dtype=np.float64)
    if w.shape != (68,) or not np.isfinite(w).all() or (w < 0).any():
        raise StudioError("weights must be 68 finite non-negative numbers")
    w = np.where(vis, w, 0.0)
    x = np.where(vis[:, None], x0, 0.0)  # unseen points: weight 0, any finite value
    mean, ids, ex = (a.copy() for a in model.landmark_rows)
    return {"x0": x0, "x": x, "vis": vis, "iod": iod, "wrow": np.repeat(w, 2), "c": np.ones(68),
            "t": x[vis].mean(axis=0), "mean": mean, "ids": ids, "ex": ex, "verts": model.landmarks.copy()}


def _magnification(points: np.ndarray, s: float, rot: np.ndarray, focal_px: float | None) -> np.ndarray:
    """Perspective magnification of each point relative to the model origin's depth."""
    if focal_px is None:
        return np.ones(len(points))
    z = points @ rot[2]  # towards the camera
    return 1.0 / np.maximum(1.0 - s * z / focal_px, 0.2)


def _bounded_ridge(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   start: np.ndarray | None = None, passes: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """argmin x'Hx/2 - g'x with lo <= x <= hi: an active-set loop on the normal
    equations (the problem is small, so this is far faster than a general
    bounded solver).

    ``start`` (n,) int, -1 / 0 / +1: the bounds to begin with (at lo / free /
    at hi), e.g. the previous solve's; returns (x, those bounds at the end).
    """
    n = len(g)
    state = np.zeros(n, dtype=np.int8) if start is None else start.copy()
    x = np.zeros(n)
    for _ in range(passes):
        fixed = state != 0
        value = np.where(state < 0, lo, hi)
        keep = ~fixed
        rhs = g[keep] - h[np.ix_(keep, fixed)] @ value[fixed]
        try:
            x[keep] = np.linalg.solve(h[np.ix_(keep, keep)], rhs)
        except np.linalg.LinAlgError as exc:
            raise StudioError(f"the landmark fit is singular ({exc})") from None
        x[fixed] = value[fixed]
        low, high = keep & (x < lo), keep & (x > hi)
        grad = g - h @ x  # release bounds the gradient pulls away from
        release = ((state < 0) & (grad > 0)) | ((state > 0) & (grad < 0))
        if not low.any() and not high.any() and not release.any():
            break
        state[low], state[high], state[release] = -1, 1, 0
    return np.clip(x, lo, hi), state


def _project(points: np.ndarray, s: float, rot: np.ndarray, t: np.ndarray, c: np.ndarray | None = None) -> np.ndarray:
    cam = points @ rot.T
    uv = np.c_[cam[:, 0], -cam[:, 1]] * s
    return (uv if c is None else uv * c[:, None]) + t
