"""``face-studio expression`` and ``face-studio viseme``: a face holding one
expression or one viseme, as a picture (PNG) or a mesh (OBJ+MTL, GLB, PLY)."""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.atomic import remove_tree
from ..base.checks import check_size
from ..base.output import OutputFile
from ..face import Face
from ..formats.face_files import read_face
from ..formats.png import save_png
from ..studio import Studio

MESH_SUFFIXES = (".obj", ".glb", ".ply")


@dataclass(frozen=True)
class ExpressionRequest:
    """``name`` (joy ... surprise) at MPEG-4 ``intensity`` 0..63 into the file ``out``."""

    face: str | Path
    name: str
    out: str | Path
    intensity: float = 63
    view: str = "front"
    size: int = 512
    force: bool = False


@dataclass(frozen=True)
class VisemeRequest:
    """``viseme`` (1..14, or one of its phonemes) at ``amount`` 0..1 into the file ``out``."""

    face: str | Path
    viseme: str | int
    out: str | Path
    amount: float = 1.0
    view: str = "front"
    size: int = 512
    force: bool = False


def run(studio: Studio, request: ExpressionRequest | VisemeRequest) -> Path:
    """Render (or export) the pose; an existing ``out`` is replaced only with ``force``.

    Returns
    -------
    Path
        The file written (an OBJ's ``.mtl`` is beside it).
    """
    from ..animation.animate import check_expression, check_viseme

    if isinstance(request, ExpressionRequest):  # before the face and its rig load (2 s)
        check_expression(request.name, request.intensity)
    else:
        check_viseme(request.viseme, request.amount)
    targets = _check_pose_output(request.out, request.force)
    size = check_size(request.size)
    face = read_face(request.face, studio.context)
    if isinstance(request, ExpressionRequest):
        vertices = face.animator.expression(request.name, request.intensity)
    else:
        vertices = face.animator.viseme(request.viseme, request.amount)
    return _write_pose(face, vertices, targets, request.view, size)


def _check_pose_output(out, force: bool) -> tuple[OutputFile, ...]:
    """The picture or mesh file (an OBJ comes with its .mtl beside it)."""
    main = OutputFile(out, force, (".png",) + MESH_SUFFIXES)
    if main.path.suffix.lower() == ".obj":
        return main, OutputFile(main.path.with_suffix(".mtl"), force)
    return (main,)


def _write_pose(face: Face, vertices: np.ndarray, targets: tuple[OutputFile, ...], view: str, size: int) -> Path:
    out = targets[0].path
    suffix = out.suffix.lower()
    with contextlib.ExitStack() as stack:
        temporaries = [stack.enter_context(t.writing()) for t in targets]
        if suffix == ".png":
            save_png(face.render_vertices(vertices, view, size), temporaries[0])
        elif suffix == ".obj":
            from ..formats.mesh_export import write_obj

            # the OBJ names its .mtl: both are made under their own names in a
            # scratch folder, then moved to the checked targets
            scratch = targets[0].scratch()
            os.mkdir(scratch)
            stack.callback(remove_tree, scratch)
            write_obj(scratch / out.name, vertices, face.mesh, face.appearance)
            os.replace(scratch / out.name, temporaries[0])
            os.replace(scratch / out.with_suffix(".mtl").name, temporaries[1])
        else:
            from ..formats.glb import write_glb
            from ..formats.mesh_export import write_ply

            {".glb": write_glb, ".ply": write_ply}[suffix](temporaries[0], vertices, face.mesh, face.appearance)
    return out
