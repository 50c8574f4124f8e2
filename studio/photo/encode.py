"""The fast first estimate (Rudomin et al. §3.4.2): a photo's 68 landmarks,
normalised by a similarity transform, are encoded in the 2D eigen-space of
the database faces' projected landmarks, and the encoding is mapped to 3D
feature points (and ICT identity weights) by ridge regressors learned on the
database's (2D, 3D) pairs.

The database faces are projected frontally, so the estimate suits near-frontal
photos; the fit (:mod:`.fit`) starts from it and handles pose, expression and
the sliding contour.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import StudioError

if TYPE_CHECKING:
    from .fit import LandmarkModel

#: The photo encoder's 2D eigen-space keeps this share of the database's
#: landmark-shape variance.
PHOTO_ENCODER_VARIANCE = 0.98
#: Ridge weight of the encoder's regressors (on unit-variance codes, 500 faces).
PHOTO_ENCODER_RIDGE = 1.0
#: Training views per database face: one frontal and neutral, the others turned
#: (yaw ±30°, pitch ±15°) with mild random expressions, so the estimate holds
#: for photos that are not frontal.
PHOTO_ENCODER_VIEWS = 4
#: Seed of those views (the encoder is the same on every run).
PHOTO_ENCODER_SEED = 20261215


def normalise(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """(n, 68, 2) or (68, 2) landmark sets moved, turned and scaled onto a
    reference (default: centred, unit size, eyes level)."""
    p = np.asarray(points, dtype=np.float64)
    single = p.ndim == 2
    p = p[None] if single else p
    p = p - p.mean(axis=1, keepdims=True)
    p = p / np.linalg.norm(p, axis=(1, 2), keepdims=True)
    if reference is None:
        eyes = p[:, 45] - p[:, 36]
        angle = -np.arctan2(eyes[:, 1], eyes[:, 0])
        c, s = np.cos(angle), np.sin(angle)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        out = np.einsum("nij,nkj->nki", rot, p)
    else:
        ref = reference - reference.mean(axis=0)
        ref = ref / np.linalg.norm(ref)
        out = np.empty_like(p)
        for k, q in enumerate(p):  # 2D orthogonal Procrustes per set (n is small)
            u, _, vt = np.linalg.svd(q.T @ ref)
            d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
            out[k] = q @ (u @ d @ vt)
    return out[0] if single else out


@dataclass(frozen=True)
class EigenEncoder:
    """The 2D eigen-space and the regressors (see the module docstring).

    Attributes
    ----------
    mean : (68, 2) float
        Normalised mean landmark configuration.
    basis : (k, 136) float
        Eigen-vectors of the normalised configurations.
    to_fdps : (k + 1, 252) float
        Ridge regression from [code, 1] to flattened FDPs (mm).
    to_identity : (k + 1, M) float
        The same to ICT identity weights.
    """

    mean: np.ndarray
    basis: np.ndarray
    to_fdps: np.ndarray
    to_identity: np.ndarray

    @classmethod
    def train(cls, model: "LandmarkModel", coefficients: np.ndarray, fdps: np.ndarray) -> "EigenEncoder":
        """Learn from database faces: (n, M) identity weights and their (n, 84, 3) FDPs.

        Each face is seen frontally, its contour landmarks on its outline as
        in a photo (the fit's rule, :func:`.fit.contour_matches`).
        """
        from .fit import JAW, contour_matches

        from .synthetic import rotation_yaw_pitch

        mesh = model.mesh
        rng = np.random.default_rng(PHOTO_ENCODER_SEED)
        rows = np.r_[mesh.landmarks68, model.band]
        deltas = mesh.identity_deltas[:, rows].astype(np.float64)  # (M, 68 + B, 3)
        ex = model.expression_deltas[:, rows].astype(np.float64)  # (E, 68 + B, 3)
        neutral = mesh.vertices[rows] + np.einsum("nm,mkd->nkd", coefficients, deltas)
        samples, targets = [], []
        for copy in range(PHOTO_ENCODER_VIEWS):
            for n, shape in enumerate(neutral):
                if copy:  # seen turned, with a mild expression (the first copy: frontal, neutral)
                    rot = rotation_yaw_pitch(rng.uniform(-30, 30), rng.uniform(-15, 15))
                    w = np.zeros(len(ex))
                    w[rng.choice(len(ex), 3, replace=False)] = rng.uniform(0, 0.6, 3)
                    shape = (shape + np.tensordot(w, ex, axes=1)) @ rot.T
                else:
                    rot = np.eye(3)
                flat = shape[:, :2] * np.array([1.0, -1.0])  # image y down
                face, band = flat[:68].copy(), flat[68:]
                face[list(JAW)] = band[contour_matches(model, band, face, np.eye(3), model.band_normals(shape[68:]))]
                samples.append(face)
                targets.append(n)
        flat2d = np.stack(samples)
        fdps = fdps[targets]
        coefficients = coefficients[targets]
        p = normalise(flat2d)
        mean = normalise(p.mean(axis=0))
        p = normalise(p, mean)
        x = (p - mean).reshape(len(p), -1)
        _, sv, vt = np.linalg.svd(x, full_matrices=False)
        var = np.cumsum(sv ** 2) / np.sum(sv ** 2)
        k = int(np.searchsorted(var, PHOTO_ENCODER_VARIANCE) + 1)
        basis = vt[:k]
        raw = x @ basis.T
        scale = np.maximum(raw.std(axis=0), 1e-12)
        codes = raw / scale  # unit variance: one ridge weight fits all
        design = np.c_[codes, np.ones(len(codes))]
        reg = PHOTO_ENCODER_RIDGE * np.eye(k + 1)
        reg[-1, -1] = 0.0
        try:
            gram = np.linalg.inv(design.T @ design + reg) @ design.T
        except np.linalg.LinAlgError as exc:
            raise StudioError(f"the encoder's regression is singular ({exc})") from None
        to_fdps = gram @ fdps.reshape(len(fdps), -1)
        to_identity = gram @ coefficients
        # fold the code scaling into the basis so that encode() is one projection
        return cls(mean, basis / scale[:, None], to_fdps, to_identity)

    def code(self, landmarks: np.ndarray) -> np.ndarray:
        """(68, 2) pixels -> (k,) standardised encoding."""
        p = normalise(normalise(landmarks), self.mean)
        return (p - self.mean).reshape(-1) @ self.basis.T

    def estimate(self, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First estimate from 68 landmarks: ((84, 3) FDPs in mm, (M,) identity weights)."""
        d = np.r_[self.code(landmarks), 1.0]
        return (d @ self.to_fdps).reshape(-1, 3), d @ self.to_identity
