"""The 68-point landmark scheme (iBUG 300-W / Multi-PIE) in a photo: the array check
every landmark source (a detector, a file, the app's editor) passes."""

from __future__ import annotations

import numpy as np

from ..base.constants import PHOTO_MIN_VISIBLE
from ..base.errors import StudioError

#: Landmarks in the scheme.
N_POINTS = 68
#: Largest landmark coordinate accepted, pixels (photos are at most 50 megapixels).
MAX_COORDINATE = 1e6


def check_landmarks(points, image_size: tuple[int, int] | None = None, name: str = "landmarks",
                    allow_missing: bool = False) -> np.ndarray:
    """Validate a (68, 2) landmark array (count, finite, inside the image);
    with ``allow_missing``, NaN rows are points not seen (at least
    ``PHOTO_MIN_VISIBLE`` must be seen)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise StudioError(f"{name}: landmarks must be (x, y) pairs")
    if len(p) != N_POINTS:
        raise StudioError(f"{name}: {len(p)} landmarks; the 68-point scheme needs exactly {N_POINTS}")
    seen = np.isfinite(p).all(axis=1)
    if np.isinf(p).any() or (not allow_missing and not seen.all()):
        raise StudioError(f"{name}: a landmark has a NaN or infinite coordinate")
    if np.isnan(p[seen]).any() or (np.isnan(p).any(axis=1) != np.isnan(p).all(axis=1)).any():
        raise StudioError(f"{name}: a landmark has one coordinate missing")
    if np.abs(p[seen]).max(initial=0.0) > MAX_COORDINATE:
        raise StudioError(f"{name}: a landmark lies beyond {MAX_COORDINATE:g} pixels: not image coordinates")
    if seen.sum() < PHOTO_MIN_VISIBLE:
        raise StudioError(f"{name}: only {int(seen.sum())} landmarks seen; at least {PHOTO_MIN_VISIBLE} needed")
    if image_size is not None:
        w, h = image_size
        q = np.where(seen[:, None], p, 0.0)
        outside = np.flatnonzero(seen & ((q[:, 0] < -0.5) | (q[:, 0] > w - 0.5) | (q[:, 1] < -0.5) | (q[:, 1] > h - 0.5)))
        if len(outside):
            raise StudioError(f"{name}: landmark(s) {', '.join(map(str, outside[:6]))} lie outside the "
                              f"{w}x{h} image")
    if seen[36] and seen[45] and np.linalg.norm(p[36] - p[45]) < 2.0:
        raise StudioError(f"{name}: the outer eye corners (36, 45) coincide: not a face")
    return p
