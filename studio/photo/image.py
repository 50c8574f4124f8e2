"""Reading the photos people bring: any format Pillow reads, turned upright
by its EXIF orientation and made 8-bit RGB, with one-line errors for files
that are not images, are truncated, or are far too large.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from ..constants import PHOTO_MAX_MEGAPIXELS
from ..errors import StudioError


@dataclass(frozen=True)
class Photo:
    """An upright RGB photo.

    Attributes
    ----------
    pixels : (H, W, 3) uint8
    name : str
        For messages and output names.
    focal_px : float or None
        Focal length in pixels from the EXIF 35 mm-equivalent focal length,
        when the file has one.
    """

    pixels: np.ndarray
    name: str
    focal_px: float | None = None

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[0])


def read_photo(source: str | Path | bytes, name: str | None = None) -> Photo:
    """Read a photo from a path or from bytes (an upload).

    Raises
    ------
    StudioError
        Not an image, truncated or corrupt, more than ``PHOTO_MAX_MEGAPIXELS``,
        or smaller than 32 pixels a side.
    """
    if isinstance(source, (bytes, bytearray)):
        name = name or "photo"
        stream = io.BytesIO(source)
    else:
        path = Path(source)
        name = name or path.name
        if not path.exists():
            raise StudioError(f"photo not found: {path}")
        if path.is_dir():
            raise StudioError(f"{path} is a folder, not a photo")
        stream = path
    limit = int(PHOTO_MAX_MEGAPIXELS * 1e6)
    try:
        with warnings.catch_warnings():
            # Pillow warns above its own limit and raises above twice it; the
            # studio's limit is checked before decoding, with its own message.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(stream) as img:
                w, h = img.size
                if w * h > limit:
                    raise StudioError(f"{name}: {w}x{h} is {w * h / 1e6:.0f} megapixels; photos may have at most "
                                      f"{PHOTO_MAX_MEGAPIXELS:g}")
                exif = img.getexif()
                img.load()
                upright = ImageOps.exif_transpose(img)
                rgb = _to_rgb(upright)
    except StudioError:
        raise
    except Image.DecompressionBombError:
        raise StudioError(f"{name}: far more than {PHOTO_MAX_MEGAPIXELS:g} megapixels (photos may have at most "
                          f"{PHOTO_MAX_MEGAPIXELS:g})") from None
    except UnidentifiedImageError:
        raise StudioError(f"{name}: not an image Pillow can read") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated or corrupt data
        raise StudioError(f"{name}: a broken or truncated image ({exc})") from None
    pixels = np.asarray(rgb, dtype=np.uint8)
    if min(pixels.shape[:2]) < 32:
        raise StudioError(f"{name}: {pixels.shape[1]}x{pixels.shape[0]} pixels is too small for a face")
    return Photo(np.ascontiguousarray(pixels), name, _focal_px(exif, pixels.shape[1], pixels.shape[0]))


def _to_rgb(img: Image.Image) -> Image.Image:
    if img.mode == "RGB":
        return img
    if img.mode in ("RGBA", "LA", "PA") or (img.mode == "P" and "transparency" in img.info):
        # composite transparency over white, as a viewer would show it
        rgba = img.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        return Image.alpha_composite(white, rgba).convert("RGB")
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        arr = np.asarray(img, dtype=np.float64)
        top = max(float(arr.max()), 1.0)
        return Image.fromarray(np.clip(arr / top * 255, 0, 255).astype(np.uint8)).convert("RGB")
    return img.convert("RGB")  # L, CMYK, YCbCr, P, 1, F ...


def _focal_px(exif, width: int, height: int) -> float | None:
    """Focal length in pixels from EXIF FocalLengthIn35mmFilm (tag 41989), if present."""
    try:
        f35 = exif.get_ifd(0x8769).get(41989) or exif.get(41989)
    except Exception:  # malformed EXIF: no focal length
        return None
    if not f35:
        return None
    try:
        f35 = float(f35)
    except (TypeError, ValueError):
        return None
    if not 8.0 <= f35 <= 1200.0:
        return None
    # 35 mm film is 36 mm wide (along the long side)
    return f35 / 36.0 * max(width, height)
