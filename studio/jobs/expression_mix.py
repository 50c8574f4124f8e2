"""``face-studio expression-mix``: a face showing a weighted mix of the six basic
expressions (the ICT scans' displacements transferred to it, or its muscles)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from PIL import Image

from ..base.atomic import atomic_path
from ..base.checks import check_formats, check_size
from ..base.errors import StudioError
from ..base.output import OutputFolder
from ..face import Face
from ..formats.face_files import read_face
from ..formats.png import save_png
from ..studio import Studio

#: What ``face-studio expression-mix`` can write.
MIX_FORMATS = ("png", "obj", "glb", "ply")
METHODS = ("displacement", "muscles")


@dataclass(frozen=True)
class ExpressionMixRequest:
    """``weights``: ``name=weight`` words (joy=0.6) or a mapping; into the folder ``out``."""

    face: str | Path
    weights: tuple[str, ...] | dict
    out: str | Path
    method: str = "displacement"
    formats: tuple[str, ...] = ("png", "glb")
    size: int = 512
    force: bool = False


@dataclass(frozen=True)
class ExpressionMixRun:
    """The face, the mix as checked (name -> weight 0..1) and the files written."""

    face: Face
    weights: dict[str, float]
    files: list[Path]


def mix_label(weights: dict[str, float]) -> str:
    """A file-name label of a mix: ``joy60_surprise30``."""
    return "_".join(f"{name}{round(100 * w)}" for name, w in weights.items()) or "neutral"


def mix_sheet(face: Face, weights: dict[str, float], size: int = 512) -> Image.Image:
    """Neutral, the displacement mix and the muscle-driven mix of one face, side by side."""
    from ..render.pictures import contact_sheet

    shapes = [face.vertices, face.expression_mix(weights, "displacement"), face.expression_mix(weights, "muscles")]
    images = [Image.fromarray(face.render_vertices(v, "front", size)) for v in shapes]
    text = ", ".join(f"{k} {w:.2f}" for k, w in weights.items())
    return contact_sheet(images, ["neutral", "ICT scans as displacements", "muscles, same action units"],
                         columns=3, title=f"{face.name}: {text}")


def run(studio: Studio, request: ExpressionMixRequest) -> ExpressionMixRun:
    """The mix, written into the folder ``out``.

    Files: ``<face>_<mix>.png`` (neutral, displacement and muscle versions
    side by side) and the chosen method's mesh as ``<face>_<mix>.obj`` /
    ``.glb`` / ``.ply``. Everything is checked before anything is written;
    the folder appears whole or not at all (a new, empty or earlier
    ``expression-mix`` folder, or ``force``).
    """
    from ..animation.expression_transfer import check_mix, parse_mix
    from ..formats.glb import write_glb
    from ..formats.mesh_export import write_obj, write_ply

    r = request
    weights = check_mix(r.weights) if isinstance(r.weights, dict) else parse_mix(r.weights)
    if r.method not in METHODS:
        raise StudioError(f"method must be 'displacement' or 'muscles', not {r.method!r}")
    formats = check_formats(r.formats, MIX_FORMATS)
    size = check_size(r.size)
    target = OutputFolder(r.out, "expression-mix", r.force)
    face = read_face(r.face, studio.context)
    stem = f"{face.name}_{mix_label(weights)}"
    vertices = face.expression_mix(weights, r.method)
    written = []
    with target.writing() as stage:
        if "png" in formats:
            with atomic_path(stage / f"{stem}.png") as tmp:
                save_png(mix_sheet(face, weights, size), tmp)
            written.append(f"{stem}.png")
        if "obj" in formats:
            write_obj(stage / f"{stem}.obj", vertices, face.mesh, face.appearance, face.texture)
            written += [f"{stem}.obj", f"{stem}.mtl", f"{stem}_skin.png", f"{stem}_head.png"]
        if "glb" in formats:
            write_glb(stage / f"{stem}.glb", vertices, face.mesh, face.appearance, face.texture)
            written.append(f"{stem}.glb")
        if "ply" in formats:
            write_ply(stage / f"{stem}.ply", vertices, face.mesh, face.appearance)
            written.append(f"{stem}.ply")
    return ExpressionMixRun(face, weights, [target.path / w for w in written])
