"""The feature-point trajectory file (JSON, ``format = "face-studio-trajectory"``,
version 1): a performer's feature points over time, in millimetres.

``{"format", "format_version": 1, "units": "mm", "fps", "points": [FDP ids],
"neutral": [[x, y, z], ...] (optional: the first frame), "frames": [[[x, y, z], ...], ...]}``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..animation.track import MAX_FPS, MAX_FRAMES, MIN_FPS
from ..animation.trajectory import Trajectory
from ..base.atomic import write_bytes_atomic
from ..base.datafile import load_json, read_text
from ..base.errors import DataFileError

FORMAT = "face-studio-trajectory"
#: A parsed JSON number list takes about ten times its text: 64 MB of text
#: is some 0.7 GB in memory, enough for an hour of 20 points at 30 fps.
MAX_BYTES = 64 << 20


def parse_trajectory(doc, where: str = "trajectory") -> Trajectory:
    """Validate a parsed trajectory document."""
    from ..generic.feature_points import load_feature_points

    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DataFileError(f"{where}: not a {FORMAT} file ('format' missing or different)")
    if doc.get("format_version") != 1:
        raise DataFileError(f"{where}: unknown format_version {doc.get('format_version')!r}")
    if doc.get("units", "mm") != "mm":
        raise DataFileError(f"{where}: units must be 'mm'")
    fps = doc.get("fps")
    if (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps)
            or not MIN_FPS <= fps <= MAX_FPS):
        raise DataFileError(f"{where}: fps must be a number from {MIN_FPS:g} to {MAX_FPS:g}")
    points = doc.get("points")
    ids = load_feature_points().ids
    if not isinstance(points, list) or not points:
        raise DataFileError(f"{where}: 'points' must list feature-point ids")
    bad = [p for p in points if p not in ids]
    if bad:
        raise DataFileError(f"{where}: unknown feature point id(s) {', '.join(map(str, bad[:5]))}")
    if len(set(points)) != len(points):
        raise DataFileError(f"{where}: a feature point is listed twice")
    frames = doc.get("frames")
    if not isinstance(frames, list) or not frames:
        raise DataFileError(f"{where}: 'frames' must be a non-empty list")
    if len(frames) > MAX_FRAMES:
        raise DataFileError(f"{where}: {len(frames):,} frames; at most {MAX_FRAMES:,} (an hour at 30 fps)")

    def block(rows, label):
        if not isinstance(rows, list) or len(rows) != len(points):
            got = len(rows) if isinstance(rows, list) else "none"
            raise DataFileError(f"{where}: {label} has {got} positions for {len(points)} points "
                                "(a point is missing)")
        try:
            arr = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataFileError(f"{where}: {label}: positions must be [x, y, z] numbers (a value is missing)") from None
        if arr.shape != (len(points), 3):
            raise DataFileError(f"{where}: {label}: positions must be [x, y, z]")
        if not np.isfinite(arr).all():
            raise DataFileError(f"{where}: {label}: NaN or infinite coordinates")
        return arr

    data = np.stack([block(f, f"frame {k}") for k, f in enumerate(frames)])
    neutral = block(doc["neutral"], "neutral") if "neutral" in doc else data[0].copy()
    return Trajectory(fps=float(fps), points=tuple(points), neutral=neutral, frames=data)


def read_trajectory(path: str | Path) -> Trajectory:
    """Read and validate a trajectory file."""
    path = Path(path)
    text = read_text(path, "trajectory file", max_bytes=MAX_BYTES)
    return parse_trajectory(load_json(text, path.name), path.name)


def write_trajectory(path: str | Path, trajectory: Trajectory) -> Path:
    """Write a trajectory file."""
    doc = {"format": FORMAT, "format_version": 1, "units": "mm", "fps": trajectory.fps,
           "points": list(trajectory.points), "neutral": np.round(trajectory.neutral, 4).tolist(),
           "frames": np.round(trajectory.frames, 4).tolist()}
    return write_bytes_atomic(path, json.dumps(doc).encode())
