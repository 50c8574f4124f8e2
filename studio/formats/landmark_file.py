"""68-point landmark files a user brings: iBUG ``.pts`` and JSON.

Pixel convention everywhere in the studio: x to the right, y down, the centre
of the top-left pixel at (0, 0). iBUG ``.pts`` files count from 1 (the centre
of the top-left pixel is (1, 1)), so 1 is subtracted on reading and added on
writing.

JSON (``format = "face-studio-landmarks"``, ``format_version = 1``)::

    {"format": "face-studio-landmarks", "format_version": 1,
     "convention": "pixels, x right, y down, top-left pixel centre at (0, 0)",
     "points": [[x, y], ... 68 pairs in iBUG order]}

Menpo's LJSON (version 2 or 3, points stored as (y, x)) is read too. In
either JSON, a point may be ``null`` (not seen): allowed only where a photo
shows part of the face, as a profile does (``allow_missing``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..base.errors import DataFileError
from ..base.datafile import load_json, read_text, text_from_bytes
from ..photo.landmarks import check_landmarks

FORMAT = "face-studio-landmarks"
FORMAT_VERSION = 1
CONVENTION = "pixels, x right, y down, top-left pixel centre at (0, 0)"
MAX_BYTES = 1 << 20


def read_landmarks(source: str | Path | bytes, image_size: tuple[int, int] | None = None,
                   name: str | None = None, allow_missing: bool = False) -> np.ndarray:
    """Read 68 landmarks.

    Parameters
    ----------
    source : path or bytes
        A ``.pts`` or ``.json`` file (by its name; bytes need ``name``).
    image_size : (width, height), optional
        When given, every point must lie within the image.
    allow_missing : bool
        Accept points given as ``null`` (JSON), returned as NaN rows.

    Returns
    -------
    (68, 2) float
        Pixels, the studio's convention.
    """
    if isinstance(source, (bytes, bytearray)):
        name = name or "landmarks"
        text = text_from_bytes(source, name, "landmarks file", MAX_BYTES)
    else:
        path = Path(source)
        name = name or path.name
        text = read_text(path, "landmarks file", max_bytes=MAX_BYTES)
    if not text.strip():
        raise DataFileError(f"{name}: empty file")
    if name.lower().endswith(".pts"):
        points = _parse_pts(text, name)
    elif name.lower().endswith((".json", ".ljson")):
        points = _parse_json(text, name)
    else:
        raise DataFileError(f"{name}: landmarks must be a .pts or .json file")
    return check_landmarks(points, image_size, name, allow_missing)


def landmarks_document(points: np.ndarray) -> dict:
    p = check_landmarks(points, allow_missing=True)
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "convention": CONVENTION,
            "points": [None if not np.isfinite(x) else [round(float(x), 3), round(float(y), 3)] for x, y in p]}


def pts_text(points: np.ndarray) -> str:
    """iBUG ``.pts`` text (1-based)."""
    p = check_landmarks(points) + 1.0
    return "version: 1\nn_points: 68\n{\n" + "".join(f"{x:.3f} {y:.3f}\n" for x, y in p) + "}\n"


def _parse_pts(text: str, name: str) -> np.ndarray:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    try:
        start, end = lines.index("{"), lines.index("}")
    except ValueError:
        raise DataFileError(f"{name}: not an iBUG .pts file (no {{ ... }} block)") from None
    header = {k.strip(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[:start])}
    rows = []
    for n, ln in enumerate(lines[start + 1:end], start=1):
        parts = ln.split()
        try:
            x, y = float(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            raise DataFileError(f"{name}: point {n} is not two numbers: {ln[:40]!r}") from None
        rows.append((x - 1.0, y - 1.0))
    if "n_points" in header and header["n_points"].isdigit() and int(header["n_points"]) != len(rows):
        raise DataFileError(f"{name}: says n_points {header['n_points']} but lists {len(rows)}")
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def _parse_json(text: str, name: str) -> np.ndarray:
    doc = load_json(text, name)
    if not isinstance(doc, dict):
        raise DataFileError(f"{name}: not a JSON object")
    if doc.get("format") == FORMAT:
        if doc.get("format_version") != FORMAT_VERSION:
            raise DataFileError(f"{name}: unknown format_version {doc.get('format_version')!r}")
        pts = doc.get("points")
        swap = False
    elif "groups" in doc and doc.get("version") in (2, 3):  # menpo LJSON: (y, x)
        groups = doc["groups"]
        group = next(iter(groups.values()), None) if isinstance(groups, dict) else None
        marks = group.get("landmarks") if isinstance(group, dict) else None
        pts = marks.get("points") if isinstance(marks, dict) else None
        swap = True
    else:
        raise DataFileError(f"{name}: 'format' must be {FORMAT!r}")
    if not isinstance(pts, list) or not all(
            p is None or (isinstance(p, list) and len(p) == 2 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in p))
            for p in pts):
        raise DataFileError(f"{name}: 'points' must be a list of [x, y] numbers (or null: not seen)")
    arr = np.array([[math.nan, math.nan] if p is None else p for p in pts], dtype=np.float64).reshape(-1, 2)
    return arr[:, ::-1] if swap else arr
