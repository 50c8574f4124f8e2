"""PNG pictures: one encoder and one compression level for every picture the studio writes."""

from __future__ import annotations

import io
from pathlib import Path
from typing import BinaryIO

import numpy as np

#: zlib level of every PNG (Pillow's default is 6). Measured on a photo command's
#: pictures (2 cores): the 816x1024 landmark overlay took 0.19 s at 6 and 0.08 s
#: at 3, and came out smaller (0.62 / 0.59 MB); a 1024² skin texture 0.09 / 0.05 s
#: (0.17 / 0.20 MB); a 1024x512 panel 0.07 / 0.03 s (0.19 / 0.21 MB). Level 1 was
#: barely faster than 3 and larger still.
PNG_COMPRESS_LEVEL = 3


def save_png(image, target: str | Path | BinaryIO) -> None:
    """Write a picture as PNG to a path or binary file (a PIL image or an
    (H, W, 3) / (H, W) uint8 array)."""
    from PIL import Image

    if isinstance(image, np.ndarray):
        image = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    # (zlib, most of the time, runs without the interpreter lock: other threads go on)
    image.save(target, format="PNG", compress_level=PNG_COMPRESS_LEVEL)


def png_data(image) -> bytes:
    """:func:`save_png`'s bytes."""
    buf = io.BytesIO()
    save_png(image, buf)
    return buf.getvalue()
