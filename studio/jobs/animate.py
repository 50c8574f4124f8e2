"""``face-studio animate``: a face animated by a .fap stream or a feature-point
trajectory, into a clip (MP4, GIF), PNG frames or an animated GLB; and the
clip renderer the speech job shares."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.checks import MAX_CLIP_SIZE, check_size
from ..base.errors import StudioError
from ..base.threads import one_blas_thread
from ..base.output import OutputFile, OutputFolder
from ..formats.face_files import read_face
from ..formats.fap_file import read_fap
from ..studio import Studio

CLIP_SUFFIXES = (".mp4", ".gif", ".glb")


@dataclass(frozen=True)
class AnimateRequest:
    """The face of the FDP file ``face`` driven by ``fap`` or ``trajectory`` into ``out``
    (a file by its suffix, or a folder for PNG frames)."""

    face: str | Path
    out: str | Path
    fap: str | Path | None = None
    trajectory: str | Path | None = None
    view: str = "front"
    size: int = 512
    antialias: bool = False
    force: bool = False


@dataclass(frozen=True)
class AnimateRun:
    """The clip, GLB or frames folder written and its frame count."""

    path: Path
    frames: int


def run(studio: Studio, request: AnimateRequest, progress=None, warn=None) -> AnimateRun:
    """Animate a face into a clip, GIF, frames folder or animated GLB.

    Every input is read and checked before anything is rendered or written:
    a bad frame anywhere fails the job at once, with no output. ``antialias``
    renders frames with 4x multisampling (about half the speed). ``out``
    with a suffix is a new file (or ``force``), without one a frames folder
    (see :mod:`studio.base.output`). ``progress(total)`` makes a bar with
    ``update(n)`` and ``close()``; ``warn(message)`` hears about FAP values
    the rig clamps.
    """
    from ..animation.faps import check_track
    from ..render.renderer import VIEWS

    r = request
    suffix = Path(str(r.out)).suffix.lower()
    if suffix and suffix not in CLIP_SUFFIXES:
        raise StudioError(f"output {Path(str(r.out)).name}: use .mp4, .gif, .glb, or a folder name for PNG frames")
    target = OutputFile(r.out, r.force, CLIP_SUFFIXES) if suffix else OutputFolder(r.out, "animate", r.force)
    if r.view not in VIEWS:
        raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {r.view!r}")
    size = check_size(r.size, maximum=MAX_CLIP_SIZE)
    if (r.fap is None) == (r.trajectory is None):
        raise StudioError("give either a .fap file or a trajectory file")
    if r.fap is not None:
        track = read_fap(r.fap)
        if len(track) == 0:
            raise StudioError(f"{Path(r.fap).name}: no frames to animate")
        count, fps = len(track), track.fps
        check_track(track, Path(r.fap).name)
    else:
        from ..formats.trajectory_file import read_trajectory

        trajectory = read_trajectory(r.trajectory)
        count, fps = len(trajectory), trajectory.fps
    face = read_face(r.face, studio.context)
    if suffix != ".glb":  # the GL context is made while the rig is built
        studio.context.renderer.warm_up(size, antialias=r.antialias)
    animator = face.animator
    states = animator.states(track, warn) if r.fap is not None else animator.trajectory_states(trajectory)
    with target.writing() as tmp:
        if suffix == ".glb":
            from ..formats.gltf import write_animated_glb

            write_animated_glb(tmp, animator, states, fps, face.appearance)
        else:
            write_clip_frames(tmp, face, states, fps, r.view, size, progress, count, antialias=r.antialias)
    return AnimateRun(target.path, count)


def write_clip_frames(out, face, states, fps: float, view: str, size: int, progress=None, count: int | None = None,
                      audio_path=None, antialias: bool = False) -> Path:
    """Render rig states of a face into a clip (MP4, GIF or PNG folder) with a progress bar.

    The states are deformed in this thread while the GL thread draws the
    frames before (:meth:`FrameSequence.frames <studio.render.sequence.FrameSequence.frames>`);
    ``antialias`` takes the slower multisampled still renderer instead.
    """
    animator = face.animator
    bar = progress(count if count is not None else len(states)) if progress else None
    poses = (animator.rig.deform(state) for state in states)
    # one BLAS thread: the frames' products are small, and OpenBLAS's idle
    # threads spin on the cores the rasteriser and the encoder need (a third
    # of the CPU time of a clip on 2 cores; see benchmarks/bench_speech.py)
    try:
        with one_blas_thread():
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


