"""Synthetic landmark photos with known answers, for tests and benchmarks:
a random ICT identity with a random expression, turned, projected, its
contour landmarks on the face's outline (as an annotator would place them),
plus pixel noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fit import JAW, LandmarkModel, contour_matches


@dataclass(frozen=True)
class SyntheticFace:
    landmarks: np.ndarray  #: (68, 2) pixels
    identity: np.ndarray  #: (M,) true ICT identity weights
    expression: np.ndarray  #: (E,) true expression weights
    rotation: np.ndarray  #: (3, 3)
    neutral: np.ndarray  #: (V, 3) the true neutral head, mm


def rotation_yaw_pitch(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Model-to-camera rotation: yaw about +y, then pitch about +x."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return rx @ ry


def synthetic_face(model: LandmarkModel, rng: np.random.Generator, yaw_max: float = 30.0, pitch_max: float = 15.0,
                   noise_px: float = 1.0, scale: float = 3.0, expressions: int = 3) -> SyntheticFace:
    """One synthetic face (identity weights N(0, 1) truncated at ±3 over all modes)."""
    identity, expression, neutral, posed = _random_person(model, rng, expressions)
    rot = rotation_yaw_pitch(rng.uniform(-yaw_max, yaw_max), rng.uniform(-pitch_max, pitch_max))
    x = seen_landmarks(model, posed, rot, scale, rng, noise_px)
    return SyntheticFace(x, identity, expression, rot, neutral)


def synthetic_front_and_profile(model: LandmarkModel, rng: np.random.Generator, noise_px: float = 1.0,
                                scale: float = 3.0, expressions: int = 3) -> tuple[SyntheticFace, SyntheticFace]:
    """One synthetic person seen twice: near the front (yaw and pitch within
    ±15° and ±10°) and in profile (yaw 75-90° to a random side), each with its
    own expression; the profile's far-side landmarks are NaN (not seen)."""
    identity, expression, neutral, posed = _random_person(model, rng, expressions)
    rot = rotation_yaw_pitch(rng.uniform(-15, 15), rng.uniform(-10, 10))
    front = SyntheticFace(seen_landmarks(model, posed, rot, scale, rng, noise_px), identity, expression, rot, neutral)
    _, expression2, _, posed2 = _random_person(model, rng, expressions, identity)
    rot2 = rotation_yaw_pitch(rng.choice([-1, 1]) * rng.uniform(75, 90), rng.uniform(-10, 10))
    side = SyntheticFace(seen_landmarks(model, posed2, rot2, scale, rng, noise_px, profile=True), identity,
                         expression2, rot2, neutral)
    return front, side


def _random_person(model: LandmarkModel, rng: np.random.Generator, expressions: int,
                   identity: np.ndarray | None = None):
    mesh = model.mesh
    if identity is None:
        identity = np.clip(rng.standard_normal(mesh.n_modes), -3.0, 3.0)
    deltas = model.expression_deltas
    expression = np.zeros(len(deltas))
    picked = rng.choice(len(deltas), size=expressions, replace=False)
    expression[picked] = rng.uniform(0.0, 0.6, size=expressions)
    neutral = mesh.identity_vertices(identity)
    return identity, expression, neutral, neutral + np.tensordot(expression, deltas, axes=1)


def seen_landmarks(model: LandmarkModel, posed: np.ndarray, rot: np.ndarray, scale: float,
                   rng: np.random.Generator, noise_px: float, profile: bool = False) -> np.ndarray:
    """(68, 2) pixels of a posed head (V, 3) turned by ``rot``, contour
    landmarks on the outline, plus noise; for a profile, landmarks on the far
    side of the midline (more than 2 mm) are NaN."""
    mesh = model.mesh
    centre = np.array([500.0, 500.0])

    def project(points):
        cam = points @ rot.T
        return np.c_[cam[:, 0], -cam[:, 1]] * scale + centre

    x = project(posed[mesh.landmarks68])
    band = project(posed[model.band])
    for k, j in zip(JAW, contour_matches(model, band, x, rot, model.band_normals(posed[model.band]))):
        x[k] = band[j]
    x = x + rng.normal(0.0, noise_px, size=x.shape)
    if profile:  # the camera sees the side whose x has the sign of its direction in the model
        near = np.sign(rot[2, 0]) * mesh.vertices[mesh.landmarks68, 0] > -2.0
        x[~near] = np.nan
    return x


def similarity_aligned(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``points`` moved, turned and scaled onto ``target`` (least squares): (n, 3).

    A single photo under a scaled-orthographic camera cannot tell a large
    face far away from a small one near: 3D errors are compared after this.
    """
    a, b = points - points.mean(axis=0), target - target.mean(axis=0)
    u, sv, vt = np.linalg.svd(a.T @ b)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float((sv * np.diag(d)).sum() / (a ** 2).sum())
    return scale * a @ rot + target.mean(axis=0)
