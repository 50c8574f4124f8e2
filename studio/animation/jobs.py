"""Animation jobs the CLI and the app run: expression pictures, FAP clips."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from PIL import Image

from ..base.errors import StudioError
from ..base.atomic import remove_tree
from ..formats.fap_file import read_fap
from ..base.output import OutputFile, OutputFolder
from .faps import check_track

MESH_SUFFIXES = (".obj", ".glb", ".ply")


def write_expression(studio, face_path, name: str, intensity: float, out, view: str = "front",
                     size: int = 512, force: bool = False) -> Path:
    """Render (or export) a face with an expression (intensity 0..63); an
    existing ``out`` is replaced only with ``force``."""
    targets = _check_pose_output(out, force)
    face = studio.load_face(face_path)
    return _write_pose(studio, face, face.animator.expression(name, intensity), targets, view, size)


def write_viseme(studio, face_path, viseme, amount: float, out, view: str = "front", size: int = 512,
                 force: bool = False) -> Path:
    """Render (or export) a face with a viseme (number or phoneme; amount 0..1); an
    existing ``out`` is replaced only with ``force``."""
    targets = _check_pose_output(out, force)
    face = studio.load_face(face_path)
    return _write_pose(studio, face, face.animator.viseme(viseme, amount), targets, view, size)


def check_size(size) -> int:
    """A clip's or picture's size in pixels, 64 to 2048."""
    if not isinstance(size, int) or not 64 <= size <= 2048:
        raise StudioError("size must be a whole number of pixels from 64 to 2048")
    return size


def _check_pose_output(out, force: bool) -> tuple[OutputFile, ...]:
    """The picture or mesh file (an OBJ comes with its .mtl beside it)."""
    main = OutputFile(out, force, (".png",) + MESH_SUFFIXES)
    if main.path.suffix.lower() == ".obj":
        return main, OutputFile(main.path.with_suffix(".mtl"), force)
    return (main,)


def _write_pose(studio, face, vertices, targets: tuple[OutputFile, ...], view: str, size: int) -> Path:
    out = targets[0].path
    suffix = out.suffix.lower()
    with contextlib.ExitStack() as stack:
        temporaries = [stack.enter_context(t.writing()) for t in targets]
        if suffix == ".png":
            Image.fromarray(face.render_vertices(vertices, view, size)).save(temporaries[0], format="PNG")
        elif suffix == ".obj":
            from ..formats.mesh_export import write_obj

            # the OBJ names its .mtl: both are made under their own names in a
            # scratch folder, then moved to the checked targets
            scratch = targets[0].scratch()
            os.mkdir(scratch)
            stack.callback(remove_tree, scratch)
            write_obj(scratch / out.name, vertices, studio.mesh, face.appearance)
            os.replace(scratch / out.name, temporaries[0])
            os.replace(scratch / out.with_suffix(".mtl").name, temporaries[1])
        else:
            from ..formats.mesh_export import write_glb, write_ply

            {".glb": write_glb, ".ply": write_ply}[suffix](temporaries[0], vertices, studio.mesh, face.appearance)
    return out


def write_animation(studio, face_path, fap_path, out, view: str = "front", size: int = 512,
                    progress=None, warn=None, trajectory_path=None, antialias: bool = False,
                    force: bool = False) -> tuple[Path, int]:
    """Animate a face from a .fap file (or a feature-point trajectory) into a clip,
    GIF, frames folder or animated GLB.

    Every input is read and checked before anything is rendered or written:
    a bad frame anywhere fails the job at once, with no output. ``antialias``
    renders frames with 4x multisampling (about half the speed). ``out``
    with a suffix is a new file (or ``force``), without one a frames folder
    (see :mod:`studio.base.output`).
    """
    from ..render.renderer import VIEWS

    suffix = Path(str(out)).suffix.lower()
    if suffix and suffix not in (".mp4", ".gif", ".glb"):
        raise StudioError(f"output {Path(str(out)).name}: use .mp4, .gif, .glb, or a folder name for PNG frames")
    target = OutputFile(out, force, (".mp4", ".gif", ".glb")) if suffix else OutputFolder(out, "animate", force)
    out = target.path
    if view not in VIEWS:
        raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
    check_size(size)
    if (fap_path is None) == (trajectory_path is None):
        raise StudioError("give either a .fap file or a trajectory file")
    if fap_path is not None:
        track = read_fap(fap_path)
        if len(track) == 0:
            raise StudioError(f"{Path(fap_path).name}: no frames to animate")
        count, fps = len(track), track.fps
        check_track(track, Path(fap_path).name)
    else:
        from .trajectory import read_trajectory

        trajectory = read_trajectory(trajectory_path)
        count, fps = len(trajectory), trajectory.fps
    face = studio.load_face(face_path)
    animator = face.animator
    states = animator.states(track, warn) if fap_path is not None else animator.trajectory_states(trajectory)
    with target.writing() as tmp:
        if suffix == ".glb":
            from ..formats.gltf import write_animated_glb

            write_animated_glb(tmp, animator, states, fps, face.appearance)
        else:
            write_clip_frames(tmp, face, states, fps, view, size, progress, count, antialias=antialias)
    return out, count


def write_clip_frames(out, face, states, fps: float, view: str, size: int, progress=None, count: int | None = None,
                      audio_path=None, antialias: bool = False) -> Path:
    """Render rig states of a face into a clip (MP4, GIF or PNG folder) with a progress bar.

    The states are deformed in this thread while the GL thread draws the
    frames before (:meth:`FrameSequence.frames <studio.render.sequence.FrameSequence.frames>`);
    ``antialias`` takes the slower multisampled still renderer instead.
    """
    from threadpoolctl import threadpool_limits

    animator = face.animator
    bar = progress(count if count is not None else len(states)) if progress else None
    poses = (animator.rig.deform(state) for state in states)
    # one BLAS thread: the frames' products are small, and OpenBLAS's idle
    # threads spin on the cores the rasteriser and the encoder need (a third
    # of the CPU time of a clip on 2 cores; see benchmarks/bench_speech.py)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            return _render_clip(out, face, poses, fps, view, size, audio_path, bar, antialias)
    finally:
        if bar is not None:
            bar.close()


def _render_clip(out, face, poses, fps, view, size, audio_path, bar, antialias) -> Path:
    from ..formats.video import write_clip

    if antialias:
        frames = (face.render_vertices(v, view, size, antialias=True) for v in poses)
        return _counted(write_clip, out, frames, fps, size, audio_path, bar)
    with face.frame_sequence(view, size) as sequence:
        return _counted(write_clip, out, sequence.frames(poses), fps, size, audio_path, bar)


def _counted(write, out, frames, fps, size, audio_path, bar):
    def ticking():
        for frame in frames:
            yield frame
            if bar is not None:
                bar.update(1)

    return write(out, ticking(), fps, size, audio_path)


#: What ``face-studio expression-mix`` can write.
MIX_FORMATS = ("png", "obj", "glb", "ply")


def mix_label(weights: dict[str, float]) -> str:
    """A file-name label of a mix: ``joy60_surprise30``."""
    return "_".join(f"{name}{round(100 * w)}" for name, w in weights.items()) or "neutral"


def mix_sheet(face, weights: dict[str, float], size: int = 512) -> Image.Image:
    """Neutral, the displacement mix and the muscle-driven mix of one face, side by side."""
    from ..render.pictures import contact_sheet

    shapes = [face.vertices, face.expression_mix(weights, "displacement"), face.expression_mix(weights, "muscles")]
    images = [Image.fromarray(face.render_vertices(v, "front", size)) for v in shapes]
    text = ", ".join(f"{k} {w:.2f}" for k, w in weights.items())
    return contact_sheet(images, ["neutral", "ICT scans as displacements", "muscles, same action units"],
                         columns=3, title=f"{face.name}: {text}")


def write_expression_mix(studio, face_path, items, out, method: str = "displacement",
                         formats=("png", "glb"), size: int = 512,
                         force: bool = False) -> tuple[list[Path], dict[str, float]]:
    """A face showing a mix of the basic expressions, written into the folder ``out``.

    ``items`` are ``name=weight`` words. Files: ``<face>_<mix>.png`` (neutral,
    displacement and muscle versions side by side) and the chosen method's
    mesh as ``<face>_<mix>.obj`` / ``.glb`` / ``.ply``. Everything is checked
    before anything is written; the folder appears whole or not at all
    (a new, empty or earlier ``expression-mix`` folder, or ``force``).
    """
    from .expression_transfer import parse_mix
    from ..face import check_formats
    from ..base.atomic import atomic_path
    from ..formats.mesh_export import write_glb, write_obj, write_ply

    weights = parse_mix(items)
    if method not in ("displacement", "muscles"):
        raise StudioError(f"method must be 'displacement' or 'muscles', not {method!r}")
    formats = check_formats(formats, MIX_FORMATS)
    check_size(size)
    target = OutputFolder(out, "expression-mix", force)
    face = studio.load_face(face_path)
    stem = f"{face.name}_{mix_label(weights)}"
    vertices = face.expression_mix(weights, method)
    written = []
    with target.writing() as stage:
        if "png" in formats:
            with atomic_path(stage / f"{stem}.png") as tmp:
                mix_sheet(face, weights, size).save(tmp, format="PNG")
            written.append(f"{stem}.png")
        if "obj" in formats:
            write_obj(stage / f"{stem}.obj", vertices, studio.mesh, face.appearance, face.texture)
            written += [f"{stem}.obj", f"{stem}.mtl"] + ([f"{stem}_skin.png"] if face.texture is not None else [])
        if "glb" in formats:
            write_glb(stage / f"{stem}.glb", vertices, studio.mesh, face.appearance, face.texture)
            written.append(f"{stem}.glb")
        if "ply" in formats:
            write_ply(stage / f"{stem}.ply", vertices, studio.mesh, face.appearance)
            written.append(f"{stem}.ply")
    return [target.path / w for w in written], weights
