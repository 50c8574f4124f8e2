"""``face-studio calibrate``: the generic face calibrated to an FDP file, exported."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.checks import check_formats, check_size
from ..base.output import OutputFolder
from ..face import Face
from ..formats.face_files import FACE_FORMATS, read_face, save_face
from ..studio import Studio


@dataclass(frozen=True)
class CalibrateRequest:
    """The face of the FDP file ``face`` into the folder ``out`` (its FDP file always, beside ``formats``)."""

    face: str | Path
    out: str | Path
    formats: tuple[str, ...] = ("obj", "glb", "ply", "png")
    size: int = 512
    force: bool = False


@dataclass(frozen=True)
class CalibrateRun:
    """The calibrated face (``face.calibration``: errors, folds) and its files."""

    face: Face
    files: list[Path]


def run(studio: Studio, request: CalibrateRequest) -> CalibrateRun:
    """Calibrate and write the face's files into ``out`` as a whole (a new,
    empty or earlier ``calibrate`` folder, or ``force``)."""
    r = request
    formats = check_formats(("fdp",) + tuple(f for f in check_formats(r.formats, FACE_FORMATS) if f != "fdp"),
                            FACE_FORMATS)
    size = check_size(r.size)
    target = OutputFolder(r.out, "calibrate", r.force)  # before any work
    face = read_face(r.face, studio.context)
    files = save_face(face, target, formats, size)
    return CalibrateRun(face, files)
