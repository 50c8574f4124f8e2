"""Photo -> landmarks -> fitted model -> FDP set -> face, and what the
``photo`` command writes beside the face: ``fit.json`` and an overlay picture.

``fit.json`` (``format = "face-studio-photo-fit"``, ``format_version = 1``):

- ``image``: file name, width and height in pixels;
- ``camera``: ``model`` ("scaled-orthographic" or "perspective"), ``scale``
  (pixels per millimetre at the model origin's depth), ``rotation`` (3x3,
  model to camera: camera x right, y up, z towards the viewer),
  ``translation`` (image position of the model origin, pixels),
  ``focal_px`` (perspective only), ``yaw_pitch_roll_deg``;
- ``landmarks``: the 68 detected or given landmarks, ``[x, y]`` pixels
  (x right, y down, the top-left pixel's centre at (0, 0)), with their
  ``source`` ("mediapipe", "file ...");
- ``reprojected``: the fitted model's 68 landmarks in the same pixels;
- ``nme``: mean distance between the two over the outer-eye-corner distance
  (all 68 points, and the 51 points 17-67 without 60 and 64, plus 8);
- ``identity``: the fitted ICT identity weights; ``expression``: the
  non-zero ICT expression weights by name;
- ``faces_found``: every detected face's box, best first, and which was used;
- ``profile`` (only with a second photo): its ``image``, ``camera``,
  ``landmarks`` (``null`` for points not seen), ``reprojected`` and
  ``expression``, as above; the identity is shared.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw

from ..errors import StudioError
from .detect import DetectedFace, detect_faces
from .fit import FitView, LandmarkModel, PhotoFit, fit_views
from .image import Photo
from .landmark_file import check_landmarks

FORMAT = "face-studio-photo-fit"
FORMAT_VERSION = 1
#: the NME points: 17-67 without the inner mouth corners 60 and 64, and the chin 8
NME_POINTS = tuple(k for k in range(17, 68) if k not in (60, 64)) + (8,)


@dataclass(frozen=True)
class PhotoResult:
    """A face made from a photo."""

    fit: PhotoFit
    photo: Photo
    points: np.ndarray  #: (84, 3) FDP set, neutral expression, mm
    landmark_source: str
    faces_found: tuple[DetectedFace, ...] = field(default=())
    face_index: int = 0
    profile: PhotoFit | None = None  #: the second (profile) photo's fit, same identity
    profile_photo: Photo | None = None
    profile_source: str | None = None

    def nme(self, points: tuple[int, ...] | None = None) -> float:
        """Reprojection error over the outer-eye-corner distance."""
        x, r = self.fit.landmarks, self.fit.reprojected
        idx = list(range(68)) if points is None else list(points)
        iod = float(np.linalg.norm(x[36] - x[45]))
        return float(np.linalg.norm(r[idx] - x[idx], axis=1).mean() / iod)


def fit_from_estimate(model: LandmarkModel, landmarks: np.ndarray, encoder=None,
                      focal_px: float | None = None, profile: np.ndarray | None = None,
                      profile_focal_px: float | None = None) -> PhotoFit | tuple[PhotoFit, PhotoFit]:
    """The landmark fit, started from the encoder's first estimate (the paper's
    eigen-encoding of the main photo) when one is given. Centring the prior
    there too fitted synthetic faces better but rendered, perspective ones
    worse than the mean face, so the fit only starts there.

    With ``profile`` landmarks ((68, 2), NaN where not seen) of a second
    photo, both are fitted with one identity and (main, profile) returned.
    """
    first = None if encoder is None else encoder.estimate(landmarks)[1]
    views = [FitView(landmarks, focal_px)]
    if profile is not None:
        views.append(FitView(profile, profile_focal_px))
    fits = fit_views(model, views, start=first)
    return fits[0] if profile is None else (fits[0], fits[1])


def fit_photo(model: LandmarkModel, fdps, photo: Photo, landmarks: np.ndarray | None = None,
              landmark_source: str = "file", face_index: int | None = None,
              backend: str = "mediapipe", encoder=None, profile: Photo | None = None,
              profile_landmarks: np.ndarray | None = None, profile_source: str = "file") -> PhotoResult:
    """Landmarks (given or detected), the fit, and the neutral FDP set.

    Parameters
    ----------
    model : LandmarkModel
    fdps : FeaturePointSet
    photo : Photo
    landmarks : (68, 2) float, optional
        Given landmarks (pixels); otherwise they are detected.
    face_index : int, optional
        Which detected face (0 = the largest, most frontal); default 0.
    encoder : EigenEncoder, optional
        The first estimate: see :func:`fit_from_estimate`.
    profile : Photo, optional
        A second photo of the same person (a profile or three-quarter view),
        fitted with the same identity to pin the face's depth.
    profile_landmarks : (68, 2) float, optional
        Its landmarks (NaN rows: not seen); otherwise detected (its largest face).
    """
    found: tuple[DetectedFace, ...] = ()
    index = 0
    if landmarks is None:
        found = tuple(detect_faces(photo.pixels, backend))
        if not found:
            raise StudioError(f"{photo.name}: no face found")
        index = 0 if face_index is None else int(face_index)
        if not 0 <= index < len(found):
            raise StudioError(f"{photo.name}: face {index} asked for, but {len(found)} face(s) found "
                              f"(0..{len(found) - 1})")
        landmarks = found[index].landmarks
        landmark_source = backend
    elif face_index not in (None, 0):
        raise StudioError("face: choose a face only when the landmarks are detected, not given")
    landmarks = check_landmarks(landmarks, photo.size, photo.name)
    side = None
    if profile is not None:
        if profile_landmarks is None:
            seen = detect_faces(profile.pixels, backend)
            if not seen:
                raise StudioError(f"{profile.name}: no face found in the profile photo; give its landmarks "
                                  f"(a JSON file may mark the points not seen as null)")
            profile_landmarks, profile_source = seen[0].landmarks, backend
        profile_landmarks = check_landmarks(profile_landmarks, profile.size, profile.name, allow_missing=True)
        fit, side = fit_from_estimate(model, landmarks, encoder, photo.focal_px, profile_landmarks, profile.focal_px)
    else:
        fit = fit_from_estimate(model, landmarks, encoder, photo.focal_px)
    neutral = model.mesh.identity_vertices(fit.identity)
    return PhotoResult(fit, photo, fdps.positions(neutral), landmark_source, found, index, side,
                       profile if side is not None else None, profile_source if side is not None else None)


def fit_document(result: PhotoResult, expression_names: tuple[str, ...]) -> dict:
    """The ``fit.json`` document (see the module docstring)."""
    f = result.fit
    w, h = result.photo.size
    doc = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "image": {"name": result.photo.name, "width": w, "height": h},
        "camera": _camera_document(f),
        "landmarks": {"source": result.landmark_source, "points": _pairs(f.landmarks)},
        "reprojected": _pairs(f.reprojected),
        "nme": {"all_68": round(result.nme(), 5), "points_17_67_and_8": round(result.nme(NME_POINTS), 5)},
        "identity": [round(float(v), 5) for v in f.identity],
        "expression": _expression_document(f, expression_names),
        "faces_found": {"used": result.face_index,
                        "boxes": [[round(float(v), 1) for v in d.box] for d in result.faces_found]},
    }
    if result.profile is not None:
        p, (pw, ph) = result.profile, result.profile_photo.size
        doc["profile"] = {"image": {"name": result.profile_photo.name, "width": pw, "height": ph},
                          "camera": _camera_document(p),
                          "landmarks": {"source": result.profile_source, "points": _pairs(p.landmarks)},
                          "reprojected": _pairs(p.reprojected),
                          "expression": _expression_document(p, expression_names)}
    return doc


def _pairs(points: np.ndarray) -> list:
    return [None if not np.isfinite(a) else [round(float(a), 3), round(float(b), 3)] for a, b in points]


def _expression_document(f: PhotoFit, names: tuple[str, ...]) -> dict:
    return {n: round(float(v), 4) for n, v in zip(names, f.expression) if v > 1e-4}


def _camera_document(f: PhotoFit) -> dict:
    camera = {"model": "perspective" if f.focal_px else "scaled-orthographic",
              "scale": round(f.scale, 6), "rotation": np.round(f.rotation, 6).tolist(),
              "translation": [round(float(v), 3) for v in f.translation],
              "yaw_pitch_roll_deg": [round(v, 2) for v in f.yaw_pitch_roll_deg]}
    if f.focal_px:
        camera["focal_px"] = round(f.focal_px, 3)
    return camera


def overlay(result: PhotoResult, max_side: int = 1024, profile: bool = False) -> Image.Image:
    """The photo (or the profile photo) with the landmarks (green) and the
    fitted model's (red)."""
    photo, fit = (result.profile_photo, result.profile) if profile else (result.photo, result.fit)
    img = Image.fromarray(photo.pixels)
    k = min(1.0, max_side / max(img.size))
    if k < 1.0:
        img = img.resize((round(img.width * k), round(img.height * k)), Image.LANCZOS)
    draw = ImageDraw.Draw(img)
    r = max(2.0, 0.006 * max(img.size))
    seen = np.isfinite(fit.landmarks).all(axis=1)  # a profile's hidden points: neither drawn
    for points, color in ((fit.landmarks, (40, 200, 60)), (fit.reprojected, (220, 40, 40))):
        for x, y in (points[seen] + 0.5) * k - 0.5:
            draw.ellipse((x - r, y - r, x + r, y + r), outline=color, width=2)
    return img
