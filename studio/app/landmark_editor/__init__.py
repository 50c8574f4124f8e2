"""Drag the 68 landmarks over the photo before fitting: a Streamlit component
whose page and script live in ``frontend/`` and are served by Streamlit
itself (offline, no CDN).

The browser shows the photo with the landmarks as draggable points (mouse,
touch, or keyboard: Tab to a point, arrow keys to move it, Shift for larger
steps) and sends them back only when the user presses "Fit these
landmarks", so that dragging does not refit on every move.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path

import numpy as np
from PIL import Image

from ...base.errors import StudioError
from ..components import component

FRONTEND = Path(__file__).parent / "frontend"
#: The photo is sent to the browser at most this many pixels on its long side.
MAX_SIDE = 1024


def editor_payload(pixels: np.ndarray, landmarks: np.ndarray, fitted: np.ndarray | None = None) -> dict:
    """The component's arguments.

    Parameters
    ----------
    pixels : (H, W, 3) uint8
        The photo.
    landmarks : (68, 2) float
        Points to edit, pixels of ``pixels`` (y down).
    fitted : (68, 2) float, optional
        The fitted model's landmarks, shown for comparison.

    Returns
    -------
    dict
        ``image`` (a JPEG data URL, at most ``MAX_SIDE`` pixels),
        ``photo_width`` and ``photo_height`` (the full photo's), ``landmarks`` and ``fitted``
        (lists of [x, y] in full-photo pixels).
    """
    h, w = pixels.shape[:2]
    picture = Image.fromarray(pixels)
    picture.thumbnail((MAX_SIDE, MAX_SIDE))
    buffer = io.BytesIO()
    picture.save(buffer, format="JPEG", quality=88)
    return {
        "image": "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode("ascii"),
        "photo_width": int(w),
        "photo_height": int(h),
        "landmarks": np.asarray(landmarks, dtype=float).round(2).tolist(),
        "fitted": None if fitted is None else np.asarray(fitted, dtype=float).round(2).tolist(),
    }


def edited_landmarks(value, size: tuple[int, int]) -> tuple[np.ndarray, int] | None:
    """The landmarks a user sent back, checked: ((68, 2) pixels, nonce), or None.

    Parameters
    ----------
    value : dict or None
        What the component returned: ``{"landmarks": [[x, y] * 68], "nonce": int}``.
    size : (width, height)
        The photo's size in pixels: points must lie on it.
    """
    if value is None:
        return None
    try:
        points = np.asarray(value["landmarks"], dtype=np.float64)
        nonce = int(value["nonce"])
    except (KeyError, TypeError, ValueError) as exc:
        raise StudioError(f"edited landmarks: not a list of 68 (x, y) pairs ({exc})") from None
    if points.shape != (68, 2) or not np.isfinite(points).all():
        raise StudioError(f"edited landmarks: 68 finite (x, y) pairs needed, not shape {points.shape}")
    w, h = size
    if (points < -0.5).any() or (points[:, 0] > w - 0.5).any() or (points[:, 1] > h - 0.5).any():
        raise StudioError("edited landmarks: a point lies outside the photo")
    return points, nonce


def landmark_editor(pixels: np.ndarray, landmarks: np.ndarray, fitted: np.ndarray | None, key: str,
                    height: int = 560):
    """Show the editor (call from a Streamlit page); returns what :func:`edited_landmarks` reads."""
    payload = editor_payload(pixels, landmarks, fitted)
    return component("landmark_editor", FRONTEND)(key=key, default=None, height=height, **payload)
