"""``face-studio blendshapes``: a face with its 52 ARKit blendshapes and 14
visemes as glTF 2.0 morph targets (GLB, metres)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.output import OutputFile
from ..face import Face
from ..formats.face_files import blendshape_glb, read_face
from ..studio import Studio


@dataclass(frozen=True)
class BlendshapesRequest:
    """The face (an FDP file, or a face) with its blendshapes into the GLB file ``out``."""

    face: str | Path | Face  #: an FDP file, or a face
    out: str | Path  #: the .glb
    force: bool = False


@dataclass(frozen=True)
class BlendshapesRun:
    """The face, the GLB written and its morph targets."""

    face: Face
    path: Path
    names: list[str]  #: the morph targets, in the file's order

    @property
    def arkit(self) -> int:
        """How many ARKit blendshapes."""
        return sum(not n.startswith("viseme_") for n in self.names)

    @property
    def visemes(self) -> int:
        """How many visemes."""
        return sum(n.startswith("viseme_") for n in self.names)


def run(studio: Studio, request: BlendshapesRequest) -> BlendshapesRun:
    """Write the GLB atomically; an existing file is replaced only with ``force``."""
    target = OutputFile(request.out, request.force, suffixes=(".glb",), what="blendshapes output")  # before any work
    face = request.face if isinstance(request.face, Face) else read_face(request.face, studio.context)
    data, names = blendshape_glb(face)
    with target.writing() as tmp:
        tmp.write_bytes(data)
    return BlendshapesRun(face, target.path, names)
