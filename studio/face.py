"""A face of the studio: an FDP set and, lazily, its calibrated head.

A thin object over the functional core: it holds the FDP set, delegates to
the :class:`~studio.studio.Studio`'s calibrator, renderer and exporters, and
caches what it computed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from .calibration.calibrate import CalibrationResult
from .base.errors import StudioError
from .generic.fapu import FAPU, compute_fapu
from .base.atomic import atomic_path
from .formats.fdp_file import write_fdp_file
from .formats.mesh_export import write_glb, write_obj, write_ply
from .base.output import OutputFile, OutputFolder, check_name
from .generic.appearance import Appearance

if TYPE_CHECKING:
    from .studio import Studio

#: What :meth:`Face.save` can write.
FORMATS = ("fdp", "obj", "glb", "ply", "png")


def check_formats(formats, allowed: tuple[str, ...] = FORMATS) -> tuple[str, ...]:
    """Validate a list of output formats (each one of ``allowed``, at least one)."""
    formats = tuple(dict.fromkeys(formats))
    bad = [f for f in formats if f not in allowed]
    if bad or not formats:
        raise StudioError(f"formats must be chosen from {', '.join(allowed)}; got {', '.join(bad) or 'none'}")
    return formats


__all__ = ["FORMATS", "Face", "check_formats", "check_name"]


@dataclass(eq=False)
class Face:
    """A face: 84 feature points and how they were made.

    Attributes
    ----------
    fdps : (84, 3) float
        Feature points, millimetres, generic face frame.
    generator : dict
        Provenance (generator name, seed, index, ...), stored in the FDP file.
    studio : Studio
    name : str
        Used for file names.
    appearance : Appearance
        Skin and iris colour, eyebrow thickness (renders, exports, the FDP file).
    texture : (S, S, 3) uint8, optional
        A photo baked into the skin's UV tile (photo faces): OBJ and GLB carry it.
    fold_reference : Face, optional
        A fold-free face this one was made from (a caricature's source): its
        mesh is what the calibration falls back to around folds.
    """

    fdps: np.ndarray
    generator: dict
    studio: "Studio" = field(repr=False)
    name: str = "face"
    appearance: Appearance = field(default_factory=Appearance)
    texture: np.ndarray | None = field(default=None, repr=False)
    fold_reference: "Face | None" = field(default=None, repr=False)

    @cached_property
    def calibration(self) -> CalibrationResult:
        """The calibrated generic face (computed once)."""
        ref = None if self.fold_reference is None else self.fold_reference.vertices
        return self.studio.calibrator.calibrate(self.fdps, fold_reference=ref)

    @property
    def vertices(self) -> np.ndarray:
        """(V, 3) calibrated mesh, millimetres."""
        return self.calibration.vertices

    @cached_property
    def animator(self):
        """The face's rig and FAP layer (built once): see :class:`~studio.animation.animate.FaceAnimator`."""
        from .animation.animate import FaceAnimator

        return FaceAnimator(self.vertices)

    @cached_property
    def expression_transfer(self):
        """The mean face's displacement fields scaled to this face (see
        :mod:`~studio.animation.expression_transfer`), built once."""
        from .animation.expression_transfer import ExpressionTransfer, fapu_ratios, scale_field

        _, units, reference, rigid = self.studio._transfer_inputs
        ratios, overall = fapu_ratios(self.fapu, reference, units, len(self.fdps))
        field = scale_field(self.vertices, self.fdps, ratios, overall, rigid)
        return ExpressionTransfer(field=field, rotation=self.calibration.rotation)

    def expression_mix(self, weights, method: str = "displacement") -> np.ndarray:
        """(V, 3) vertices of this face showing a mix of the basic expressions.

        Parameters
        ----------
        weights : dict
            Expression name (joy ... surprise) -> weight 0..1 (1 = full intensity).
        method : {"displacement", "muscles"}
            The ICT scans' displacements transferred to this face, or the
            muscle rig driven by the same action units.
        """
        from .animation.expression_transfer import check_mix, compose, mix_vector

        mix = mix_vector(check_mix(weights))
        if method == "muscles":
            return self.animator.expression_mix(mix)
        if method != "displacement":
            raise StudioError(f"method must be 'displacement' or 'muscles', not {method!r}")
        scan_weights = self.studio._transfer_inputs[0]
        return self.vertices + self.expression_transfer.apply(compose(scan_weights, mix, self.studio.mesh.expression_deltas))

    def blendshapes(self) -> tuple[list[str], np.ndarray]:
        """This face's 52 ARKit blendshapes and 14 visemes: names and (66, V, 3)
        float32 offsets from :attr:`vertices` (mm), built once (about 20 MB);
        see :mod:`~studio.animation.blendshapes`."""
        names, fields = self._blendshapes
        return list(names), fields

    @cached_property
    def _blendshapes(self) -> tuple[tuple[str, ...], np.ndarray]:
        from .animation.blendshapes import face_blendshapes

        mesh = self.studio.mesh
        names, fields = face_blendshapes(self.expression_transfer, self.animator, mesh.expression_names,
                                         mesh.expression_deltas)
        fields.setflags(write=False)  # shared by every caller
        return tuple(names), fields

    def write_blendshapes(self, path: str | Path, force: bool = False) -> tuple[Path, list[str]]:
        """Write the face with its blendshapes as glTF 2.0 morph targets (GLB,
        metres; the photo texture too where there is one), atomically; an
        existing file is replaced only with ``force``.

        Returns
        -------
        path : Path
        names : list of str
            The morph targets, in the file's order.
        """
        from .animation.faps import viseme_phonemes
        from .formats.gltf import blendshape_glb_bytes
        target = OutputFile(path, force, suffixes=(".glb",), what="blendshapes output")
        names, fields = self.blendshapes()
        visemes = {f"viseme_{n:02d}": " ".join(p) for n, p in viseme_phonemes().items()}
        data = blendshape_glb_bytes(self.vertices, self.studio.mesh, names, fields, self.appearance, self.texture,
                                    extras={"visemePhonemes": visemes, "face": self.name})
        with target.writing() as tmp:
            tmp.write_bytes(data)
        return target.path, names

    @cached_property
    def fapu(self) -> FAPU:
        return compute_fapu(self.fdps, self.studio.feature_points)

    @cached_property
    def measures(self) -> dict[str, float]:
        """Identikit measures (``rules/measures.toml``) of the FDP set."""
        values = self.studio.measures.evaluate(self.fdps)
        return dict(zip(self.studio.measures.names, map(float, values)))

    @cached_property
    def mahalanobis(self) -> float:
        """Plausibility: Mahalanobis distance from the mean face in the FDP model."""
        return float(self.studio.model.mahalanobis(self.fdps))

    def render(self, view: str = "front", size: int = 512, antialias: bool = True) -> Image.Image:
        """A rendered picture of the calibrated face (cached per view, size and antialiasing;
        without it, about half the time with jagged silhouettes: for live previews)."""
        key = (view, size, bool(antialias))
        if key not in self._renders:
            self._renders[key] = Image.fromarray(self.render_vertices(self.vertices, view, size,
                                                                      antialias=bool(antialias)))
        return self._renders[key]

    def render_vertices(self, vertices: np.ndarray, view: str = "front", size: int = 512, **kwargs) -> np.ndarray:
        """Render any pose of this face (same topology) with its appearance (and its
        photo texture, sampled at the vertices): (size, size, 3) uint8."""
        a = self.appearance
        if self.texture is not None:
            kwargs.setdefault("colors", self._textured_colors)
        return self.studio.renderer.render(vertices, view, size, skin_color=a.skin_color, iris_color=a.iris_color,
                                           brow_thickness=a.eyebrow_thickness, **kwargs).color

    def frame_sequence(self, view: str = "front", size: int = 512):
        """A fast renderer of many poses of this face from one camera, with its
        appearance: a :class:`~studio.render.sequence.FrameSequence` (a context manager)."""
        a = self.appearance
        colors = self._textured_colors if self.texture is not None else None
        return self.studio.renderer.sequence(view, size, skin_color=a.skin_color, iris_color=a.iris_color,
                                             brow_thickness=a.eyebrow_thickness, colors=colors)

    @cached_property
    def _textured_colors(self) -> np.ndarray:
        """(V, 3) sRGB: the painted colours, the face skin's from the texture."""
        from .formats.mesh_export import TEXTURED_MATERIAL, vertex_colors

        mesh = self.studio.mesh
        colors = vertex_colors(mesh, self.appearance)
        sel = mesh.triangle_material == mesh.material_index(TEXTURED_MATERIAL)
        verts, uvi = mesh.triangles[sel].ravel(), mesh.triangle_uvs[sel].ravel()
        uv = mesh.uvs[uvi].astype(np.float64)
        size = self.texture.shape[0]
        col = np.clip(np.rint(uv[:, 0] * size - 0.5), 0, size - 1).astype(int)
        row = np.clip(np.rint((1.0 - uv[:, 1]) * size - 0.5), 0, size - 1).astype(int)
        colors[verts] = self.texture[row, col] / 255.0
        return colors

    @cached_property
    def _renders(self) -> dict[tuple[str, int, bool], Image.Image]:
        return {}

    def panel(self, size: int = 512) -> Image.Image:
        """Front and three-quarter views side by side: (2 size, size)."""
        img = Image.new("RGB", (2 * size, size))
        img.paste(self.render("front", size), (0, 0))
        img.paste(self.render("three_quarter", size), (size, 0))
        return img

    def release(self) -> None:
        """Drop the cached head and pictures (long runs keep memory bounded)."""
        for key in ("calibration", "_renders", "animator", "_textured_colors", "expression_transfer", "_blendshapes"):
            self.__dict__.pop(key, None)

    def save(self, folder: "str | Path | OutputFolder", formats=FORMATS, size: int = 512, force: bool = False,
             command: str = "face") -> list[Path]:
        """Write the face's files (:meth:`write_files`) into ``folder`` as a whole.

        The folder must be new, empty or an earlier output of the same
        ``command``, unless ``force``: see :mod:`studio.base.output`. An
        :class:`~studio.base.output.OutputFolder` already checked is used as it is.

        Returns
        -------
        list of Path
            The files, in their final folder.
        """
        formats = check_formats(formats)
        target = folder if isinstance(folder, OutputFolder) else OutputFolder(folder, command, force)
        with target.writing() as stage:
            written = self.write_files(stage, formats, size)
        return [target.path / w for w in written]

    def write_files(self, folder: str | Path, formats=FORMATS, size: int = 512) -> list[str]:
        """Write the face's files into an existing folder (no checks of what is there).

        Files: ``<name>.fdp.json``, ``<name>.obj`` + ``.mtl`` (+ ``<name>_skin.png``
        with a texture), ``<name>.glb``, ``<name>.ply`` and ``<name>.png`` (front
        and three-quarter views).

        Returns
        -------
        list of str
            The file names written.
        """
        formats = check_formats(formats)
        stage = Path(folder)
        written: list[str] = []
        if "fdp" in formats:
            write_fdp_file(stage / f"{self.name}.fdp.json", self.fdps, dict(self.generator), self.measures,
                           self.appearance)
            written.append(f"{self.name}.fdp.json")
        if "obj" in formats:
            write_obj(stage / f"{self.name}.obj", self.vertices, self.studio.mesh, self.appearance, self.texture)
            written += [f"{self.name}.obj", f"{self.name}.mtl"] + (
                [f"{self.name}_skin.png"] if self.texture is not None else [])
        if "glb" in formats:
            write_glb(stage / f"{self.name}.glb", self.vertices, self.studio.mesh, self.appearance, self.texture)
            written.append(f"{self.name}.glb")
        if "ply" in formats:
            write_ply(stage / f"{self.name}.ply", self.vertices, self.studio.mesh, self.appearance)
            written.append(f"{self.name}.ply")
        if "png" in formats:
            with atomic_path(stage / f"{self.name}.png") as tmp:
                self.panel(size).save(tmp, format="PNG")
            written.append(f"{self.name}.png")
        return written
