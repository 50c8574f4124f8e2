"""The argument checks every public entry point shares.

One rule per kind of argument, so that a value one command accepts is
accepted by every command (counts, seeds, sigmas, picture sizes, file names,
output formats). Each check returns the value in its canonical type or
raises :class:`~studio.base.errors.StudioError` with a message naming the
argument.
"""

from __future__ import annotations

import math
import numbers

from .errors import StudioError

#: Smallest and largest picture or frame side a user may ask for, pixels.
MIN_SIZE = 64
MAX_SIZE = 4096
#: Largest frame side of a clip: a 30 fps clip at 2048² is already 360 MB a second raw.
MAX_CLIP_SIZE = 2048
#: Longest file-name stem a user may give (leaves room for suffixes in 255 bytes).
MAX_NAME = 64
#: Widest truncation, in standard deviations, beyond which faces are not plausible.
MAX_SIGMA = 10.0


def check_count(count, name: str = "count", maximum: int = 100_000) -> int:
    """A number of faces: a whole number from 1 to ``maximum``."""
    if isinstance(count, bool) or not isinstance(count, numbers.Integral):
        raise StudioError(f"{name} must be a whole number, not {count!r}")
    if count <= 0:
        raise StudioError(f"{name} must be at least 1, not {count}")
    if count > maximum:
        raise StudioError(f"{name} {count} is more than the {maximum} this command makes at once")
    return int(count)


def check_seed(seed, name: str = "seed") -> int:
    """A seed: a non-negative whole number."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise StudioError(f"{name} must be a non-negative integer, not {seed!r}")
    return int(seed)


def check_sigma(sigma, name: str = "sigma") -> float:
    """A truncation limit in standard deviations: above 0, at most :data:`MAX_SIGMA`."""
    try:
        value = float(sigma)
    except (TypeError, ValueError):
        raise StudioError(f"{name} must be a number, not {sigma!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise StudioError(f"{name} must be a positive number of standard deviations, not {sigma!r}")
    if value > MAX_SIGMA:
        raise StudioError(f"{name} {value:g} is beyond {MAX_SIGMA:g} standard deviations: "
                          f"faces would not be plausible")
    return value


def check_size(size, name: str = "size", maximum: int = MAX_SIZE, minimum: int = MIN_SIZE) -> int:
    """A picture's or frame's side in pixels: a whole number from ``minimum`` to ``maximum``."""
    if isinstance(size, bool) or not isinstance(size, numbers.Integral) or not minimum <= size <= maximum:
        raise StudioError(f"{name} must be a whole number of pixels from {minimum} to {maximum}, not {size!r}")
    return int(size)


def check_name(name, what: str = "file name") -> str:
    """A file-name stem from the user: 1 to 64 letters, digits, ``-`` or ``_``
    (never a path: no separators, no dots, no spaces)."""
    if not isinstance(name, str):
        raise StudioError(f"{what}: expected text, not {type(name).__name__}")
    if not name or len(name) > MAX_NAME or not all(c.isalnum() or c in "-_" for c in name):
        raise StudioError(f"{what} {name[:80]!r}: use 1 to {MAX_NAME} letters, digits, '-' or '_' "
                          f"(a file name, not a path)")
    return name


def clean_stem(text, default: str) -> str:
    """A file-name stem made from a name the user did not choose for it (an
    uploaded file's): the part before the first dot, unsafe characters
    dropped, at most 64 characters; ``default`` when nothing is left."""
    stem = "".join(c for c in str(text).split(".")[0] if c.isalnum() or c in "-_")[:MAX_NAME]
    return stem or default


def check_formats(formats, allowed: tuple[str, ...], name: str = "formats") -> tuple[str, ...]:
    """Output formats: at least one, each one of ``allowed`` (repeats dropped, order kept)."""
    if isinstance(formats, str):
        formats = tuple(x.strip() for x in formats.split(",") if x.strip())
    formats = tuple(dict.fromkeys(formats))
    bad = [f for f in formats if f not in allowed]
    if bad or not formats:
        raise StudioError(f"{name} must be chosen from {', '.join(allowed)}; got {', '.join(map(str, bad)) or 'none'}")
    return formats
