"""A photo with its landmarks and the fitted model's drawn over it."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw


def landmark_overlay(result, max_side: int = 1024, profile: bool = False) -> Image.Image:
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
