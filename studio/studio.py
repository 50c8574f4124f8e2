"""The studio: one object that builds (once) and shares the generic face, the
facial database, the statistical model, the calibrator and the renderer, and
makes faces with them."""

from __future__ import annotations

import io
import json
import logging
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np
from PIL import Image

from .calibration.calibrate import Calibrator, check_fdp_array
from .calibration.rigid import RigidPart, load_rigid_parts
from .base.errors import StudioError
from .face import FORMATS, Face, check_formats
from .generators.random import random_fdp_sets
from .generic.feature_points import FeaturePointSet, load_feature_points
from .generic.mesh import GenericMesh, load_generic_mesh
from .base.atomic import atomic_path, write_bytes_atomic
from .base.output import OutputFolder, clean_stem
from .formats.fdp_file import read_fdp_file
from .population.database import FaceDatabase, build_database, check_count, default_database
from .population.measures import MeasureSet, load_measures
from .population.pca import FDPModel, fit_fdp_model
from .generators.identikit import IdentikitSpace, check_request, solve_identikit
from .generators.identikit_rules import IdentikitRules, load_identikit_rules
from .population.sampling import check_seed, check_sigma
from .generic.appearance import Appearance

log = logging.getLogger(__name__)

#: Most faces one ``random`` run makes (crowds at scale are a separate job).
MAX_RANDOM_COUNT = 10_000
RUN_FORMAT = "face-studio-run"


@dataclass
class RandomRun:
    """What a random run wrote."""

    out: Path
    faces: list[Face]
    folders: list[Path]
    contact_sheet: Path | None
    manifest: Path
    files: list[Path] = field(default_factory=list)


#: the gallery's identikit sheet: (face_shape, chin_shape) requests
GALLERY_SHAPES = (("oval", "round"), ("round", "round"), ("square", "square"),
                  ("rectangular", "angular"), ("triangular", "pointed"), ("heart", "pointed"))
#: the gallery's speech clip: bilabials, open vowels and rounded ones
SPEECH_DEMO_TEXT = "Papa bought a map of the moon, and we will go there by boat."


class Studio:
    """Facade over the studio's data and engines (everything built lazily, once).

    Parameters
    ----------
    model_path : str or Path, optional
        A saved FDP model to use instead of fitting one on the default database.
    """

    def __init__(self, model_path: str | Path | None = None):
        self._model_path = Path(model_path) if model_path else None

    # --- shared data and engines -------------------------------------------
    @cached_property
    def mesh(self) -> GenericMesh:
        return load_generic_mesh()

    @cached_property
    def feature_points(self) -> FeaturePointSet:
        return load_feature_points()

    @cached_property
    def parts(self) -> tuple[RigidPart, ...]:
        return load_rigid_parts()

    @cached_property
    def measures(self) -> MeasureSet:
        return load_measures()

    @cached_property
    def database(self) -> FaceDatabase:
        return default_database()

    @cached_property
    def model(self) -> FDPModel:
        if self._model_path is not None:
            return FDPModel.load(self._model_path)
        db = self.database
        return fit_fdp_model(db.fdps, db.fdp_ids, meta={"database_faces": len(db), "database_seed": db.seed,
                                                         "database_sigma": db.sigma})

    @cached_property
    def proportion_stats(self):
        """The database's facial proportions (``rules/proportions.toml``): mean and SD of each."""
        from .population.proportions import ProportionStats, load_proportions

        return ProportionStats.of(load_proportions(), self.database.fdps)

    @cached_property
    def _caricature_inputs(self) -> tuple[np.ndarray, tuple]:
        """The model's modes in mm per SD, and each rigid part's feature points
        with the skin points it follows (computed once, used by every caricature)."""
        model = self.model
        return model.components * model.sigma[:, None], tuple((p.fdp_rows, p.follow_rows) for p in self.parts)

    @cached_property
    def _transfer_inputs(self) -> tuple:
        """What every expression transfer needs: the expressions' ICT shape
        weights (6, E), the FAPU of each point and axis, the mean face's FAPU,
        the rigid parts' vertices (computed once)."""
        from .animation.expression_transfer import axis_units, load_expression_scan_weights
        from .animation.faps import load_faps
        from .generic.fapu import compute_fapu

        fdps = self.feature_points
        return (load_expression_scan_weights(self.mesh.expression_names), axis_units(load_faps(), fdps.index),
                compute_fapu(fdps.positions(self.mesh.vertices), fdps), tuple(p.vertices for p in self.parts))

    @cached_property
    def calibrator(self) -> Calibrator:
        return Calibrator(self.mesh, self.feature_points)

    @cached_property
    def renderer(self):
        from .render.renderer import FaceRenderer

        return FaceRenderer(self.mesh, self.feature_points)

    # --- faces --------------------------------------------------------------
    def face_from_fdps(self, points, generator: dict | None = None, name: str = "face",
                       appearance: Appearance | None = None) -> Face:
        """A face from an (84, 3) FDP array (millimetres, generic frame)."""
        return Face(fdps=check_fdp_array(points), generator=dict(generator or {}), studio=self, name=name,
                    appearance=appearance or Appearance())

    def load_face(self, path: str | Path) -> Face:
        """A face from an FDP file; a photo face's skin texture is read from the
        ``<stem>_skin.png`` saved beside it, when it is there."""
        doc = read_fdp_file(path)
        stem = clean_stem(Path(path).name, "face")
        face = self.face_from_fdps(doc.points, doc.generator, name=stem, appearance=doc.appearance)
        skin = Path(path).with_name(f"{Path(path).name.split('.')[0]}_skin.png")
        if "texture_from_photo" in doc.generator and skin.is_file():
            face.texture = read_skin_texture(skin)
        return face

    def random_faces(self, count: int, seed: int = 0, sigma: float = 3.0, start: int = 0) -> list[Face]:
        """Random faces ``start .. start + count - 1`` of a seed (each depends on (seed, index) only)."""
        count = check_count(count, maximum=MAX_RANDOM_COUNT)
        seed, sigma = check_seed(seed), check_sigma(sigma)
        sets = random_fdp_sets(self.model, seed, count, sigma, self.parts, self.feature_points,
                               self.mesh.vertices, start=start)
        model_info = {"components": self.model.n_components, **self.model.meta}
        return [self.face_from_fdps(p, {"name": "random", "seed": seed, "index": start + k, "sigma": sigma,
                                        "model": model_info}, name=f"face_{start + k:04d}")
                for k, p in enumerate(sets)]

    # --- identikit ------------------------------------------------------------
    @cached_property
    def identikit_rules(self) -> IdentikitRules:
        return load_identikit_rules()

    @cached_property
    def identikit_space(self) -> IdentikitSpace:
        """Population statistics of the identikit (built once, about 2 s with the database)."""
        return IdentikitSpace(self.model, self.database, self.identikit_rules, self.measures, self.parts,
                              self.feature_points, self.mesh.vertices)

    def appearance(self, skin_tone: str | None = None, eye_color: str | None = None,
                   eyebrow_thickness: float | None = None) -> Appearance:
        """An appearance from the identikit's choices (``rules/identikit.toml``); None keeps the default."""
        rules = self.identikit_rules.appearance
        skin = rules.skin(skin_tone or rules.default_skin_tone)
        eye = rules.eye(eye_color or rules.default_eye_color)
        thickness = rules.brow_default if eyebrow_thickness is None else eyebrow_thickness
        try:
            thickness = float(thickness)
        except (TypeError, ValueError):
            raise StudioError(f"eyebrow_thickness = {eyebrow_thickness!r} is not a number") from None
        lo, hi = rules.brow_range
        if not np.isfinite(thickness) or not lo <= thickness <= hi:
            raise StudioError(f"eyebrow_thickness = {eyebrow_thickness!r}: allowed {lo:g}..{hi:g}")
        return Appearance(skin.color, eye.color, thickness, (("skin_tone", skin.name), ("eye_color", eye.name)))

    def identikit(self, values: dict | None = None, positions: dict | None = None, categories: dict | None = None,
                  appearance: Appearance | None = None, name: str = "identikit") -> Face:
        """The most plausible face meeting slider values and category choices.

        Parameters
        ----------
        values : dict of str to float, optional
            Slider measures in their units (mm), within the population's range.
        positions : dict of str to float, optional
            Slider positions 0..100 % (database minimum .. maximum).
        categories : dict of str to str, optional
            E.g. ``{"face_shape": "oval", "chin_shape": "square"}``.
        appearance : Appearance, optional
            See :meth:`appearance`.

        Returns
        -------
        Face
            ``face.generator["unmet"]`` lists the requests it could not meet
            (empty when all are met), each with by how much.
        """
        space = self.identikit_space
        request = check_request(space, values, positions, categories)
        result = solve_identikit(space, request)
        generator = {
            "name": "identikit",
            "requests": {"values": {k: round(v, 4) for k, v in request.values.items()},
                         "categories": dict(request.categories)},
            "source": result.source,
            "unmet": [{"request": u.name, "wanted": u.wanted, "got": u.got, "off_by": round(u.off_by, 4),
                       "unit": u.unit} for u in result.unmet],
        }
        return self.face_from_fdps(result.points, generator, name=name, appearance=appearance)

    def identikit_table(self) -> str:
        """The identikit's sliders (population range, median), shapes and looks, as text."""
        space, rules = self.identikit_space, self.identikit_rules
        lines = ["sliders (NAME=P% of the population's range, or NAME=VALUE in the unit):"]
        for s in rules.sliders:
            lo, hi = space.shown_range(s.measure)
            lines.append(f"  {s.measure:<18} {s.label:<18} {lo:7.1f} .. {hi:7.1f}"
                         f" {s.unit}  (median {space.quantile(s.measure, 50):.1f})")
        for d in rules.descriptors:
            counts = np.bincount(space.database_labels[d.name], minlength=len(d.choices))
            lines.append(f"{d.name} ({d.label}): " + ", ".join(
                f"{c.name} ({n} of {len(space.database_points)} database faces)" for c, n in zip(d.choices, counts)))
        a = rules.appearance
        lines.append("skin_tone: " + ", ".join(s.name for s in a.skin_tones) + f" (default {a.default_skin_tone})")
        lines.append("eye_color: " + ", ".join(s.name for s in a.eye_colors) + f" (default {a.default_eye_color})")
        lines.append(f"eyebrow_thickness: {a.brow_range[0]:g} .. {a.brow_range[1]:g} (default {a.brow_default:g})")
        return "\n".join(lines)

    def identikit_from_settings(self, settings: dict[str, str], name: str = "identikit") -> Face:
        """:meth:`identikit` from text settings, as the CLI takes them.

        ``slider=70%`` (position), ``slider=52mm`` or ``slider=52`` (value in
        the slider's unit), ``face_shape=oval``, ``skin_tone=tan``,
        ``eye_color=green``, ``eyebrow_thickness=1.5``.
        """
        rules = self.identikit_rules
        values, positions, categories, look = {}, {}, {}, {}
        descriptors = {d.name for d in rules.descriptors}
        for key, raw in settings.items():
            text = str(raw).strip()
            if key in rules.slider_names:
                unit = rules.slider(key).unit
                if text.endswith("%"):
                    positions[key] = _number_or_error(key, text[:-1], "a slider position like 70%")
                else:
                    number = text[: -len(unit)] if text.endswith(unit) else text
                    values[key] = _number_or_error(key, number, f"a slider position like 70% or a value in {unit}")
            elif key in descriptors:
                categories[key] = text
            elif key in ("skin_tone", "eye_color", "eyebrow_thickness"):
                look[key] = text
            else:
                known = list(rules.slider_names) + sorted(descriptors) + ["skin_tone", "eye_color", "eyebrow_thickness"]
                raise StudioError(f"unknown setting {key!r}; known: {', '.join(known)}")
        appearance = self.appearance(look.get("skin_tone"), look.get("eye_color"), look.get("eyebrow_thickness"))
        return self.identikit(values, positions, categories, appearance, name=name)

    # --- photo --------------------------------------------------------------
    @cached_property
    def landmark_model(self):
        """The ICT model at its 68 landmarks, for photo fits (built once)."""
        from .photo.fit import LandmarkModel

        return LandmarkModel(self.mesh)

    @cached_property
    def photo_encoder(self):
        """The fast first estimate from 2D landmarks (trained on the database once, ~4 s)."""
        from .photo.encode import EigenEncoder

        db = self.database
        return EigenEncoder.train(self.landmark_model, db.coefficients, db.fdps)

    def photo(self, source, landmarks=None, face: int | None = None, backend: str = "mediapipe",
              name: str | None = None, texture: bool = True, landmarks_name: str | None = None,
              profile=None, profile_landmarks=None, profile_landmarks_name: str | None = None):
        """A face from one photo.

        Parameters
        ----------
        source : path or bytes
            The photo (any format Pillow reads; EXIF orientation applied).
        landmarks : path, bytes or (68, 2) array, optional
            Given 68-point landmarks (``.pts`` or JSON, or pixels); otherwise detected.
        face : int, optional
            Which detected face, 0 = the largest and most frontal (the default).
        backend : str
            Landmark detector.
        name : str, optional
            The face's file name stem (default: the photo's).
        texture : bool
            Bake the photo into the skin's UV layout (``face.texture``).
        landmarks_name : str, optional
            File name of landmarks given as bytes (its extension tells the format).
        profile : path or bytes, optional
            A second photo of the same person, in profile or three-quarter
            view: fitted with the same identity, it pins the face's depth.
        profile_landmarks : path, bytes or (68, 2) array, optional
            Its landmarks (JSON ``null`` / NaN: not seen); otherwise detected.
        profile_landmarks_name : str, optional
            As ``landmarks_name``, for ``profile_landmarks``.

        Returns
        -------
        Face, PhotoResult
        """
        from .photo.image import read_photo
        from .formats.landmark_file import read_landmarks
        from .photo.pipeline import fit_photo

        def given(points, photo, file_name, missing):
            if points is None or isinstance(points, np.ndarray):
                return points, "file"
            file_name = (file_name or "landmarks") if isinstance(points, (bytes, bytearray)) else Path(points).name
            return read_landmarks(points, photo.size, name=file_name, allow_missing=missing), f"file {file_name}"

        photo = read_photo(source, name=None if not isinstance(source, (bytes, bytearray)) else (name or "photo"))
        landmarks, source_text = given(landmarks, photo, landmarks_name, False)
        side = side_text = None
        if profile is not None:
            side = read_photo(profile, name=None if not isinstance(profile, (bytes, bytearray)) else "profile")
            profile_landmarks, side_text = given(profile_landmarks, side, profile_landmarks_name, True)
        elif profile_landmarks is not None:
            raise StudioError("profile landmarks given without a profile photo")
        result = fit_photo(self.landmark_model, self.feature_points, photo, landmarks, source_text, face, backend,
                           self.photo_encoder, side, profile_landmarks, side_text or "file")
        stem = clean_stem(name or Path(photo.name).name, "photo")
        generator = {"name": "photo", "photo": photo.name, "landmarks": result.landmark_source,
                     "nme": round(result.nme(), 5), "yaw_pitch_roll_deg": [round(v, 2) for v in
                                                                            result.fit.yaw_pitch_roll_deg]}
        if result.warnings:  # doubts about the fit, for the CLI and the face's record
            generator["fit_warnings"] = list(result.warnings)
        if result.profile is not None:
            generator["profile"] = {"photo": side.name, "landmarks": result.profile_source,
                                    "yaw_pitch_roll_deg": [round(v, 2) for v in result.profile.yaw_pitch_roll_deg]}
        made = self.face_from_fdps(result.points, generator, name=stem)
        if texture:
            from .photo.texture import bake

            fit = result.fit
            posed = self.mesh.identity_vertices(fit.identity) + np.tensordot(
                fit.expression.astype(np.float32), self.mesh.expression_deltas, axes=1)
            made.texture, seen, skin = bake(self.mesh, posed, fit, photo.pixels)
            # the rest of the head (back, ears, neck) in the face's own skin colour
            made.appearance = Appearance(tuple(float(c) for c in skin), None, 1.0, (("skin_tone", "from photo"),))
            made.generator["texture_from_photo"] = round(float((seen > 0.5).mean()), 4)
        return made, result

    def caricature(self, face: Face, factor: float, top: int | None = None,
                   proportions: tuple[str, ...] | None = None):
        """A caricature (factor > 1) or anti-caricature (factor < 1) of a face.

        Parameters
        ----------
        face : Face
        factor : float
            0 (the mean face) .. ``CARICATURE_MAX_FACTOR``; 1 is the face itself.
        top : int, optional
            Exaggerate the face's ``top`` most distinctive proportions only.
        proportions : tuple of str, optional
            Exaggerate these proportions (names of ``rules/proportions.toml``).
            Without ``top`` or ``proportions``: the whole difference from the
            mean face.

        Returns
        -------
        Face, Caricature
            The new face (same appearance and texture) and the arithmetic.
        """
        from .generators.caricature import caricature

        stats = self.proportion_stats
        modes, parts = self._caricature_inputs
        c = caricature(face.fdps, self.model.mean, stats, factor, top, proportions, modes, parts)
        names = stats.proportions.names
        generator = {"name": "caricature", "factor": c.factor, "mode": c.mode,
                     "exaggerated": list(c.selected) if c.mode == "proportions" else "difference from the mean face",
                     "proportions_z": {n: [round(float(a), 3), round(float(b), 3)]
                                       for n, a, b in zip(names, c.z_before, c.z_after)},
                     "source": {"name": face.name, "generator": face.generator}}
        made = self.face_from_fdps(c.points, generator, name=f"{face.name}_caricature", appearance=face.appearance)
        made.texture = face.texture  # the same UV layout: a photo face keeps its skin
        made.fold_reference = face  # where the exaggeration would fold the skin, it gives way to the source
        return made, c

    def write_photo(self, out: str | Path, source, landmarks=None, face: int | None = None,
                    backend: str = "mediapipe", formats=FORMATS, size: int = 512, profile=None,
                    profile_landmarks=None, force: bool = False) -> tuple[Face, list[Path]]:
        """:meth:`photo`, then write the face's files, ``fit.json`` and
        ``landmarks.png`` (the photo with the given and fitted landmarks; with
        a profile photo also ``profile_landmarks.png``) into ``out`` as a
        whole (a new, empty or earlier ``photo`` folder, or ``force``: see
        :mod:`studio.base.output`)."""
        from .photo.pipeline import fit_document, overlay

        formats = check_formats(formats)
        target = OutputFolder(out, "photo", force)
        made, result = self.photo(source, landmarks, face, backend, profile=profile,
                                  profile_landmarks=profile_landmarks)
        with target.writing() as stage:
            names = made.write_files(stage, formats, size)
            doc = fit_document(result, self.mesh.expression_names)
            write_bytes_atomic(stage / "fit.json", (json.dumps(doc, indent=1) + "\n").encode())
            pictures = ["landmarks.png"] + (["profile_landmarks.png"] if result.profile is not None else [])
            for picture in pictures:
                with atomic_path(stage / picture) as tmp:
                    overlay(result, profile=picture.startswith("profile")).save(tmp, format="PNG")
        return made, [target.path / n for n in names + ["fit.json"] + pictures]

    # --- jobs ---------------------------------------------------------------
    def write_random(self, out: str | Path, count: int, seed: int = 0, sigma: float = 3.0,
                     formats=FORMATS, size: int = 512,
                     progress: Callable[[int, int], None] | None = None, force: bool = False) -> RandomRun:
        """Make random faces and write each into ``out/face_NNNN/``.

        For more than one face a contact sheet (``contact_sheet.png``) is
        written too, and always a ``manifest.json``. Arguments are checked
        before anything is written; the run's files appear together when it
        is done, or not at all (``out``: a new, empty or earlier ``random``
        folder, or ``force``: see :mod:`studio.base.output`).
        """
        count = check_count(count, maximum=MAX_RANDOM_COUNT)
        seed, sigma = check_seed(seed), check_sigma(sigma)
        formats = check_formats(formats)
        if not isinstance(size, int) or not 64 <= size <= 4096:
            raise StudioError("size must be a whole number of pixels from 64 to 4096")
        target = OutputFolder(out, "random", force)
        faces = self.random_faces(count, seed, sigma)
        with target.writing() as stage:
            run = self._write_random_into(stage, faces, seed, sigma, count, formats, size, progress)
        out_dir = target.path
        moved = [out_dir / p.relative_to(stage) for p in run.files]
        return RandomRun(out=out_dir, faces=faces, folders=[out_dir / p.name for p in run.folders],
                         contact_sheet=None if run.contact_sheet is None else out_dir / run.contact_sheet.name,
                         manifest=out_dir / run.manifest.name, files=moved)

    def _write_random_into(self, out_dir: Path, faces: list[Face], seed: int, sigma: float, count: int,
                           formats, size: int, progress) -> RandomRun:
        folders, files, thumbs = [], [], []
        for k, face in enumerate(faces):
            folder = out_dir / face.name
            folder.mkdir()
            files += [folder / n for n in face.write_files(folder, formats, size)]
            folders.append(folder)
            if count > 1:
                thumbs.append(face.render("three_quarter", size).resize((256, 256), Image.LANCZOS))
            face.release()
            if progress:
                progress(k + 1, count)
        sheet = None
        if count > 1:
            from .render.pictures import contact_sheet

            sheet = out_dir / "contact_sheet.png"
            image = contact_sheet(thumbs, [f"#{f.generator['index']}  D={f.mahalanobis:.1f}" for f in faces],
                                  columns=min(8, max(4, int(np.ceil(np.sqrt(count))))),
                                  title=f"Face Studio random faces: seed {seed}, ±{sigma:g} SD "
                                        f"(D = Mahalanobis distance from the mean face)")
            with atomic_path(sheet) as tmp:
                image.save(tmp, format="PNG")
            files.append(sheet)
        manifest = {
            "format": RUN_FORMAT, "format_version": 1, "generator": "random", "seed": seed, "sigma": sigma,
            "count": count, "formats": list(formats), "image_size": size,
            "faces": [{"index": f.generator["index"], "folder": f.name, "mahalanobis": round(f.mahalanobis, 4),
                       "files": sorted(p.name for p in files if p.parent == out_dir / f.name)} for f in faces],
            "contact_sheet": sheet.name if sheet else None,
        }
        path = write_bytes_atomic(out_dir / "manifest.json", (json.dumps(manifest, indent=2) + "\n").encode())
        return RandomRun(out=out_dir, faces=faces, folders=folders, contact_sheet=sheet, manifest=path,
                         files=files + [path])

    def write_database(self, out: str | Path, count: int, seed: int, sigma: float,
                       force: bool = False) -> list[Path]:
        """Build a facial database and write its table, statistics, plot and PCA model
        into ``out`` as a whole (a new, empty or earlier ``database`` folder, or ``force``)."""
        count = check_count(count)
        seed, sigma = check_seed(seed), check_sigma(sigma)
        target = OutputFolder(out, "database", force)
        db = build_database(count, seed, sigma)
        with target.writing() as stage:
            files = db.write(stage)
            model = fit_fdp_model(db.fdps, db.fdp_ids, meta={"database_faces": len(db), "database_seed": db.seed,
                                                             "database_sigma": db.sigma})
            files.append(model.save(stage / "fdp_model.npz"))
        return [target.path / p.name for p in files]

    @staticmethod
    def _portrait(face: Face, vertices: np.ndarray, size: int) -> Image.Image:
        """A face close-up for the sheets: (size, 1.15 size)."""
        full = Image.fromarray(face.render_vertices(vertices, "front", 2 * size))
        return (full.crop((size // 4, size // 5, 2 * size - size // 4, 2 * size - size // 5 - size // 10))
                .resize((size, int(size * 1.15)), Image.LANCZOS))

    def expression_sheet(self, faces: list[Face], size: int = 320) -> Image.Image:
        """The six basic expressions (full intensity) on each face, one row per face."""
        from .animation.faps import EXPRESSIONS
        from .render.pictures import contact_sheet

        images, captions = [], []
        for face in faces:
            animator = face.animator
            for name in ("neutral",) + EXPRESSIONS:
                v = face.vertices if name == "neutral" else animator.expression(name, 63)
                images.append(self._portrait(face, v, size))
                captions.append(f"{name} ({face.name})")
        return contact_sheet(images, captions, columns=7,
                             title="The six MPEG-4 basic expressions (FAP 2, intensity 63) on three random faces")

    def expression_transfer_sheet(self, faces: list[Face], size: int = 240) -> Image.Image:
        """Each face: the six expressions as the ICT scans' displacements
        transferred to it (first row) and driven by its muscles (second row)."""
        from .animation.faps import EXPRESSIONS
        from .render.pictures import contact_sheet

        images, captions = [], []
        for face in faces:
            for method in ("displacement", "muscles"):
                images.append(self._portrait(face, face.vertices, size))
                captions.append(f"{face.name} neutral")
                for name in EXPRESSIONS:
                    images.append(self._portrait(face, face.expression_mix({name: 1.0}, method), size))
                    captions.append(f"{name}, {'scans' if method == 'displacement' else 'muscles'}")
        return contact_sheet(images, captions, columns=7,
                             title="Expression transfer: the ICT scans as FAPU-scaled displacements (odd rows) "
                                   "beside the muscle rig driven by the same action units (even rows)")

    def caricature_sheet(self, faces: list[Face], factors=(0.5, 1.0, 1.5, 2.0), size: int = 280) -> Image.Image:
        """Each face at several exaggeration factors (difference from the mean),
        captioned with its distinctiveness (proportion z-scores, SD)."""
        from .render.pictures import contact_sheet

        images, captions = [], []
        for face in faces:
            for f in factors:
                made, c = self.caricature(face, f)
                images.append(self._portrait(made, made.vertices, size))
                captions.append(f"{face.name} x{f:g}: {c.distinctiveness:.1f} SD, D={made.mahalanobis:.1f}")
        return contact_sheet(images, captions, columns=len(factors),
                             title="Caricatures: the difference from the mean face x0.5 (anti-caricature), "
                                   "x1, x1.5, x2")

    def viseme_sheet(self, face: Face, size: int = 256) -> Image.Image:
        """Jaw opening steps and the 14 MPEG-4 visemes on one face (lower face close-ups)."""
        from .animation.faps import load_visemes
        from .formats.fap_file import FapTrack
        from .render.pictures import contact_sheet

        animator = face.animator
        phonemes = {1: "p b m", 2: "f v", 3: "th", 4: "t d", 5: "k g", 6: "ch j sh", 7: "s z", 8: "n l", 9: "r",
                    10: "A (car)", 11: "e (bed)", 12: "I (tip)", 13: "Q (top)", 14: "U (book)"}
        shapes, captions = [], []
        for value in (0, 360, 720, 1080):
            track = FapTrack.empty(1, 25)
            track.values[0, 3] = value
            shapes.append(next(animator.frames(track)))
            captions.append(f"open_jaw {value} MNS")
        for number in sorted(load_visemes()):
            shapes.append(animator.viseme(number))
            captions.append(f"viseme {number}: {phonemes[number]}")
        images = []
        for v in shapes:
            full = Image.fromarray(self.renderer.render(v, "front", 4 * size).color)
            w = 4 * size
            images.append(full.crop((int(0.3 * w), int(0.55 * w), int(0.7 * w), int(0.85 * w))).resize((size, int(size * 0.75))))
        return contact_sheet(images, captions, columns=6,
                             title=f"Jaw opening (FAP 3) and the 14 visemes (FAP 1) on {face.name}")

    def identikit_shape_sheet(self, combos=GALLERY_SHAPES, size: int = 320) -> Image.Image:
        """Identikit faces asked only for a face and a chin shape, each captioned with
        what the rules classify it as (front and three-quarter views)."""
        from .render.pictures import contact_sheet

        space, images, captions = self.identikit_space, [], []
        for face_shape, chin_shape in combos:
            face = self.identikit(categories={"face_shape": face_shape, "chin_shape": chin_shape})
            for view in ("front", "three_quarter"):
                images.append(face.render(view, 512).resize((size, size), Image.LANCZOS))
            got = (space.label(face.fdps, "face_shape"), space.label(face.fdps, "chin_shape"))
            captions += [f"asked {face_shape} face, {chin_shape} chin",
                         f"classified {got[0]}, {got[1]}; D={face.mahalanobis:.1f}"]
        return contact_sheet(images, captions, columns=4, title="Identikit: face shape x chin shape requests")

    def speech_sheet(self, face: Face, text: str = SPEECH_DEMO_TEXT, size: int = 256,
                     count: int = 12) -> Image.Image:
        """The first ``count`` sounding phonemes of a spoken text, each the clip's
        frame nearest its centre (lower-face close-ups, 30 fps, with blinks and
        head motion as in the clip)."""
        from .animation.faps import FapFrame, load_visemes
        from .render.pictures import contact_sheet
        from .speech.phonemes import load_phoneme_table
        from .speech.track import SpeechStyle, speech_track
        from .speech.tts import synthesize

        fps = 30.0
        speech = synthesize(text, "en-us")
        table = load_phoneme_table()
        track = speech_track(speech.phonemes, speech.sample_rate, speech.duration, fps, load_visemes(),
                             SpeechStyle(), table)
        animator = face.animator
        images, captions = [], []
        for ph in speech.phonemes:
            viseme = table.viseme(ph.symbol)
            if viseme < 1:
                continue  # a pause, or a sound the mouth does not shape
            centre = 0.5 * (ph.start + ph.end) / speech.sample_rate
            k = min(int(round(centre * fps)), len(track) - 1)
            frame = FapFrame(track.values[k], tuple(track.visemes[k]), tuple(track.expressions[k]))
            v = animator.rig.deform(animator.faps.state(frame))
            w = 4 * size
            full = Image.fromarray(self.renderer.render(v, "front", w).color)
            images.append(full.crop((int(0.3 * w), int(0.55 * w), int(0.7 * w), int(0.85 * w)))
                          .resize((size, int(size * 0.75)), Image.LANCZOS))
            captions.append(f"/{ph.symbol}/ viseme {viseme}, frame {k} ({k / fps:.2f} s)")
            if len(images) == count:
                break
        return contact_sheet(images, captions, columns=6, title=f"{face.name} says: {text}")

    def write_speech_demo(self, out: str | Path, face: Face, text: str = SPEECH_DEMO_TEXT,
                          size: int = 320) -> list[Path]:
        """``speech.mp4`` (the face saying a line, with sound) and ``speech_frames.png``
        (its frames at the phonemes' centres)."""
        from .speech.clip import write_speech

        out_dir = Path(out)
        clip = write_speech(self, face, text, [out_dir / "speech.mp4"], size=size, expression="joy:20", force=True)
        sheet = out_dir / "speech_frames.png"
        with atomic_path(sheet) as tmp:
            self.speech_sheet(face, text).save(tmp, format="PNG")
        return [*clip.files, sheet]

    def write_gallery(self, out: str | Path, seed: int = 2026, count: int = 16, force: bool = False) -> list[Path]:
        """Regenerate the gallery: a contact sheet of random faces, the feature-point
        annotation picture, the measure distributions plot, the expression,
        viseme, identikit, caricature and expression-transfer sheets, the demo clip
        and the speech clip with its frames, into ``out`` as a whole (a new,
        empty or earlier ``gallery`` folder, or ``force``)."""
        target = OutputFolder(out, "gallery", force)
        with target.writing() as stage:
            files = self._write_gallery_into(stage, seed, count)
        return [target.path / p.name for p in files]

    def _write_gallery_into(self, out_dir: Path, seed: int, count: int) -> list[Path]:
        from .render.pictures import contact_sheet, feature_point_sheet
        from .render.plots import measure_distributions

        files = []
        faces = self.random_faces(count, seed, 3.0)
        thumbs = [f.render("three_quarter", 512).resize((320, 320), Image.LANCZOS) for f in faces]
        sheet = contact_sheet(thumbs, [f"seed {seed} #{f.generator['index']}  D={f.mahalanobis:.1f}" for f in faces],
                              columns=4, title=f"{count} random faces (seed {seed}, ±3 SD of the population)")
        for name, image in (("random_faces.png", sheet),
                            ("feature_points.png", feature_point_sheet(self.mesh.vertices, self.feature_points)),
                            ("measure_distributions.png", measure_distributions(self.database)),
                            ("expressions.png", self.expression_sheet(faces[:3])),
                            ("visemes.png", self.viseme_sheet(faces[3])),
                            ("identikit_shapes.png", self.identikit_shape_sheet()),
                            ("caricatures.png", self.caricature_sheet(faces[5:9])),
                            ("expression_transfer.png", self.expression_transfer_sheet(faces[5:9]))):
            with atomic_path(out_dir / name) as tmp:
                image.save(tmp, format="PNG")
            files.append(out_dir / name)
        files += self.write_demo_clip(out_dir, faces[4])
        files += self.write_speech_demo(out_dir, faces[9])
        return files

    def write_demo_clip(self, out: str | Path, face: Face, size: int = 256) -> list[Path]:
        """The demonstration FAP stream (``demo_clip.fap``) and the clip it makes
        on a face (``demo_clip.gif``)."""
        from .animation.demo import demo_track
        from .formats.fap_file import write_fap
        from .formats.video import write_gif

        out_dir = Path(out)
        track = demo_track()
        animator = face.animator
        frames = (self.renderer.render(v, "front", 2 * size).color for v in animator.frames(track))
        box = tuple(int(round(c * 2 * size)) for c in (0.2, 0.24, 0.8, 0.84))  # brows to chin
        small = (np.asarray(Image.fromarray(f).crop(box).resize((size, size), Image.LANCZOS)) for f in frames)
        return [write_fap(out_dir / "demo_clip.fap", track), write_gif(out_dir / "demo_clip.gif", small, track.fps)]


def read_skin_texture(path: str | Path) -> np.ndarray:
    """(S, S, 3) uint8 skin texture from a PNG (square, 64 to 8192 pixels)."""
    from .base.datafile import read_bytes
    from .photo.image import MAX_BYTES

    data = read_bytes(path, "skin texture", MAX_BYTES)
    try:
        with Image.open(io.BytesIO(data)) as img:
            if img.width != img.height or not 64 <= img.width <= 8192:
                raise StudioError(f"{Path(path).name}: a skin texture must be square, 64 to 8192 pixels; "
                                  f"got {img.width}x{img.height}")
            return np.asarray(img.convert("RGB"))
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as exc:
        raise StudioError(f"{Path(path).name}: not a readable PNG skin texture ({exc})") from None


def _number_or_error(name: str, text: str, expected: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise StudioError(f"{name} = {text!r}: give {expected}") from None
    if not np.isfinite(value):
        raise StudioError(f"{name} = {text!r}: give {expected}")
    return value
