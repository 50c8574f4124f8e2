"""Animation jobs the CLI and the app run: expression pictures, FAP clips."""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from ..errors import StudioError
from ..io.atomic import atomic_path, prepare_output_dir
from ..io.fap_file import read_fap
from .faps import check_track

MESH_SUFFIXES = (".obj", ".glb", ".ply")


def write_expression(studio, face_path, name: str, intensity: float, out, view: str = "front",
                     size: int = 512) -> Path:
    """Render (or export) a face with an expression (intensity 0..63)."""
    out = _check_pose_output(out)
    face = studio.load_face(face_path)
    return _write_pose(studio, face, face.animator.expression(name, intensity), out, view, size)


def write_viseme(studio, face_path, viseme, amount: float, out, view: str = "front", size: int = 512) -> Path:
    """Render (or export) a face with a viseme (number or phoneme; amount 0..1)."""
    out = _check_pose_output(out)
    face = studio.load_face(face_path)
    return _write_pose(studio, face, face.animator.viseme(viseme, amount), out, view, size)


def _check_pose_output(out) -> Path:
    out = Path(out)
    if out.suffix.lower() not in (".png",) + MESH_SUFFIXES:
        raise StudioError(f"output {out.name}: use .png, .obj, .glb or .ply")
    return out


def _write_pose(studio, face, vertices, out: Path, view: str, size: int) -> Path:
    suffix = out.suffix.lower()
    prepare_output_dir(out.parent if str(out.parent) else ".")
    if suffix == ".png":
        image = Image.fromarray(face.render_vertices(vertices, view, size))
        with atomic_path(out) as tmp:
            image.save(tmp, format="PNG")
        return out
    from ..io.mesh_export import write_glb, write_obj, write_ply

    {".obj": write_obj, ".glb": write_glb, ".ply": write_ply}[suffix](out, vertices, studio.mesh, face.appearance)
    return out


def write_animation(studio, face_path, fap_path, out, view: str = "front", size: int = 512,
                    progress=None, warn=None, trajectory_path=None, antialias: bool = False) -> tuple[Path, int]:
    """Animate a face from a .fap file (or a feature-point trajectory) into a clip,
    GIF, frames folder or animated GLB.

    Every input is read and checked before anything is rendered or written:
    a bad frame anywhere fails the job at once, with no output. ``antialias``
    renders frames with 4x multisampling (about half the speed).
    """
    from ..io.video import write_clip
    from ..render.renderer import VIEWS

    out = Path(out)
    if view not in VIEWS:
        raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
    if not isinstance(size, int) or not 64 <= size <= 2048:
        raise StudioError("size must be a whole number of pixels from 64 to 2048")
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
    prepare_output_dir(out.parent if str(out.parent) else ".")
    if out.suffix.lower() == ".glb":
        from .gltf import write_animated_glb

        write_animated_glb(out, animator, states, fps, face.appearance)
        return out, count
    bar = progress(count) if progress else None

    def frames():
        for state in states:
            yield face.render_vertices(animator.rig.deform(state), view, size, antialias=antialias)
            if bar is not None:
                bar.update(1)

    try:
        write_clip(out, frames(), fps, size)
    finally:
        if bar is not None:
            bar.close()
    return out, count
