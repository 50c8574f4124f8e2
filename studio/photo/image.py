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

from ..base.errors import StudioError
from ..base.datafile import read_bytes

#: Photos larger than this many megapixels are refused before decoding (a
#: guard against decompression bombs; a 50 MP camera photo is fine).
PHOTO_MAX_MEGAPIXELS = 50.0

#: Longest side of a photo, pixels. OpenCV and MediaPipe abort the process
#: (SIGABRT, no message) on a side of 32,768 or more; no camera makes 16k.
MAX_SIDE = 16384
#: Longest side over shortest: a face photo is no strip (and a 200000x32
#: strip was the upload that brought the detector down).
MAX_ASPECT = 8.0
#: Largest photo file: a 50-megapixel JPEG is some 30 MB.
MAX_BYTES = 64 << 20


def check_dimensions(width: int, height: int, name: str = "photo") -> None:
    """Refuse sizes no detector should see (read from the header, before decoding).

    Raises
    ------
    StudioError
        Sides beyond :data:`MAX_SIDE` or below 32, an aspect beyond
        :data:`MAX_ASPECT`, more than ``PHOTO_MAX_MEGAPIXELS``.
    """
    if max(width, height) > MAX_SIDE:
        raise StudioError(f"{name}: {width}x{height} pixels; a photo's sides may be at most {MAX_SIDE:,} pixels")
    if min(width, height) < 32:
        raise StudioError(f"{name}: {width}x{height} pixels is too small for a face")
    if max(width, height) > MAX_ASPECT * min(width, height):
        raise StudioError(f"{name}: {width}x{height} pixels is a strip, not a photo (sides at most "
                          f"{MAX_ASPECT:g} to 1)")
    if width * height > PHOTO_MAX_MEGAPIXELS * 1e6:
        raise StudioError(f"{name}: {width}x{height} is {width * height / 1e6:.0f} megapixels; photos may have "
                          f"at most {PHOTO_MAX_MEGAPIXELS:g}")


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
        if len(source) > MAX_BYTES:
            raise StudioError(f"{name}: {len(source):,} bytes; a photo file may have at most {MAX_BYTES:,}")
        stream = io.BytesIO(source)
    else:
        path = Path(source)
        name = name or path.name
        if not path.exists():
            raise StudioError(f"photo not found: {path}")
        stream = io.BytesIO(read_bytes(path, "photo", MAX_BYTES))
    try:
        with warnings.catch_warnings():
            # Pillow warns above its own limit and raises above twice it; the
            # studio's limit is checked before decoding, with its own message.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(stream) as img:
                check_dimensions(*img.size, name)  # from the header: nothing is decoded yet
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
    check_dimensions(pixels.shape[1], pixels.shape[0], name)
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
