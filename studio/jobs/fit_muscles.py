"""``face-studio fit-muscles``: fit the muscles to the ICT action-unit scans;
with ``write``, rewrite the shipped presets table ``generic_face/au_presets.toml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.atomic import write_bytes_atomic
from ..base.paths import generic_face_dir
from ..studio import Studio


@dataclass(frozen=True)
class FitMusclesRun:
    table: str  #: the fit per action unit, as text
    written: Path | None  #: the presets file, when rewritten


def run(studio: Studio, write: bool = False, progress=None) -> FitMusclesRun:
    """Fit every action unit; with ``write``, replace the presets file atomically.
    ``progress(done, total, au)`` after each unit (see :func:`~studio.animation.fit.fit_action_units`)."""
    from ..animation.fit import fit_action_units, fit_table, presets_document

    fits = fit_action_units(progress=progress)
    path = None
    if write:
        from ..animation.rig import FaceRig

        names = FaceRig(studio.mesh.vertices).muscle_names
        path = write_bytes_atomic(generic_face_dir() / "au_presets.toml", presets_document(fits, names).encode())
    return FitMusclesRun(fit_table(fits), path)
