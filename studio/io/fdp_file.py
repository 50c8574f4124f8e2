"""The FDP calibration file: a face's 84 MPEG-4 feature points and FAPUs.

JSON, UTF-8, schema ``face-studio-fdp`` version 1 (documented in the README,
"FDP file format")::

    {
      "format": "face-studio-fdp",
      "format_version": 1,
      "units": "mm",
      "axes": "...",
      "feature_points": {"2.1": [x, y, z], ..., "11.6": [x, y, z]},
      "fapu": {"IRISD0": ..., "ES0": ..., "ENS0": ..., "MNS0": ..., "MW0": ...,
               "units": {"IRISD": ..., "ES": ..., "ENS": ..., "MNS": ..., "MW": ..., "AU": 1e-05}},
      "generator": {...},          # optional: how the set was made
      "measures": {...},           # optional: identikit measures (mm)
      "appearance": {...}          # optional: skin and iris colours, eyebrow thickness
    }

All 84 points of groups 2-11 are required, in the generic face's frame. The
FAPUs are recomputed from the points on reading (they are in the file for
other tools).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..generic.fapu import FAPU, compute_fapu
from ..generic.feature_points import load_feature_points
from ..render.materials import Appearance
from .atomic import write_bytes_atomic
from .datafile import read_text, text_from_bytes

FORMAT = "face-studio-fdp"
FORMAT_VERSION = 1
AXES = ("+x is the subject's left, +y up, +z out of the face; the generic face's origin and "
        "orientation (generic_face/), millimetres")
#: A real FDP file is a few kilobytes; anything far larger is not one.
MAX_BYTES = 1 << 20
_DECIMALS = 4


@dataclass
class FDPFile:
    """Contents of an FDP calibration file.

    Attributes
    ----------
    points : (84, 3) float
        Feature points in standard id order, millimetres.
    fapu : FAPU
    generator : dict
        How the set was made (free-form, JSON-compatible).
    measures : dict of str to float
    """

    points: np.ndarray
    fapu: FAPU
    generator: dict = field(default_factory=dict)
    measures: dict = field(default_factory=dict)
    appearance: "Appearance | None" = None


def _round(x: float) -> float:
    value = round(float(x), _DECIMALS)
    return 0.0 if value == 0 else value  # no "-0.0": byte-identical output


def fdp_document(points: np.ndarray, generator: dict | None = None, measures: dict | None = None,
                 appearance: "Appearance | None" = None) -> dict:
    """The JSON document for an FDP set (validated)."""
    fdps = load_feature_points()
    p = np.asarray(points, dtype=np.float64)
    if p.shape != (len(fdps), 3):
        raise DataFileError(f"an FDP set has {len(fdps)} points of 3 coordinates, not shape {p.shape}")
    if not np.isfinite(p).all():
        raise DataFileError("FDP coordinates contain NaN or infinite values")
    fapu = compute_fapu(p, fdps)
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "units": "mm",
        "axes": AXES,
        "feature_points": {pid: [_round(c) for c in row] for pid, row in zip(fdps.ids, p)},
        "fapu": {**{k: _round(v) for k, v in fapu.to_dict().items()},
                 "units": {k: (v if k == "AU" else round(v, 8)) for k, v in fapu.units.items()}},
    }
    if generator:
        doc["generator"] = generator
    if measures:
        doc["measures"] = {k: _round(v) for k, v in measures.items()}
    if appearance is not None and appearance != Appearance():
        doc["appearance"] = appearance.to_dict()
    return doc


def fdp_bytes(points: np.ndarray, generator: dict | None = None, measures: dict | None = None,
              appearance: "Appearance | None" = None) -> bytes:
    """The FDP file's bytes (deterministic for the same input)."""
    doc = fdp_document(points, generator, measures, appearance)
    return (json.dumps(doc, indent=2, ensure_ascii=False) + "\n").encode("utf-8")


def write_fdp_file(path: str | Path, points: np.ndarray, generator: dict | None = None,
                   measures: dict | None = None, appearance: "Appearance | None" = None) -> Path:
    """Write an FDP file atomically (deterministic bytes for the same input)."""
    return write_bytes_atomic(path, fdp_bytes(points, generator, measures, appearance))


def parse_fdp_document(doc, where: str = "FDP file") -> FDPFile:
    """Validate a parsed FDP document."""
    if not isinstance(doc, dict):
        raise DataFileError(f"{where}: not a JSON object")
    if doc.get("format") != FORMAT:
        raise DataFileError(f"{where}: 'format' must be {FORMAT!r}")
    version = doc.get("format_version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise DataFileError(f"{where}: unknown format_version {version!r} (this release reads {FORMAT_VERSION})")
    if doc.get("units", "mm") != "mm":
        raise DataFileError(f"{where}: units must be 'mm'")
    table = doc.get("feature_points")
    if not isinstance(table, dict):
        raise DataFileError(f"{where}: 'feature_points' must be an object of id -> [x, y, z]")
    fdps = load_feature_points()
    unknown = [k for k in table if k not in fdps.ids]
    if unknown:
        raise DataFileError(f"{where}: unknown feature point id(s) {', '.join(map(str, unknown[:5]))}")
    missing = [k for k in fdps.ids if k not in table]
    if missing:
        raise DataFileError(f"{where}: missing feature point(s) {', '.join(missing[:8])}"
                            + (f" and {len(missing) - 8} more" if len(missing) > 8 else ""))
    points = np.empty((len(fdps), 3))
    for row, pid in enumerate(fdps.ids):
        value = table[pid]
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value)):
            raise DataFileError(f"{where}: feature point {pid} must be [x, y, z] numbers")
        if not all(math.isfinite(c) for c in value):
            raise DataFileError(f"{where}: feature point {pid} has a NaN or infinite coordinate")
        points[row] = value
    try:
        fapu = compute_fapu(points, fdps)
    except Exception as exc:  # StudioError: name the file
        raise DataFileError(f"{where}: {exc}") from None
    generator = doc.get("generator", {})
    measures = doc.get("measures", {})
    appearance = Appearance.from_dict(doc["appearance"], f"{where}: appearance") if "appearance" in doc else None
    return FDPFile(points=points, fapu=fapu, generator=generator if isinstance(generator, dict) else {},
                   measures=measures if isinstance(measures, dict) else {}, appearance=appearance)


def read_fdp_file(path: str | Path) -> FDPFile:
    """Read and validate an FDP file.

    Raises
    ------
    DataFileError
        One line naming the file and the problem.
    """
    path = Path(path)
    return parse_fdp_text(read_text(path, "FDP file", max_bytes=MAX_BYTES), path.name)


def parse_fdp_bytes(data: bytes, where: str = "FDP file") -> FDPFile:
    """Read and validate an FDP file's bytes (e.g. an upload); errors as :func:`read_fdp_file`."""
    return parse_fdp_text(text_from_bytes(data, where, "FDP file", MAX_BYTES), where)


def parse_fdp_text(text: str, where: str = "FDP file") -> FDPFile:
    """Parse and validate an FDP file's text."""
    if not text.strip():
        raise DataFileError(f"{where}: empty file")
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{where}: malformed or truncated JSON ({exc.msg} at line {exc.lineno}, "
                            f"column {exc.colno})") from None
    except ValueError as exc:
        raise DataFileError(f"{where}: {exc}") from None
    except RecursionError:
        raise DataFileError(f"{where}: JSON nested too deeply") from None
    return parse_fdp_document(doc, where)


def _reject_constant(name: str):
    raise ValueError(f"non-finite number {name} in JSON")
