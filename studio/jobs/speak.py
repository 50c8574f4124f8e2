"""``face-studio speak``: text -> audio and phonemes -> FAP track -> frames -> files.

One synthesis feeds every output asked for: an MP4 (H.264 + AAC audio), a
GIF (no sound), a WAV, the ``.fap`` track and an animated GLB. Everything is
checked before anything is written, and each file appears whole or not at
all. Frames are rendered and piped to the encoder one at a time, so memory
does not grow with the clip's length.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import StudioError
from ..base.atomic import remove_tree
from ..base.checks import MAX_CLIP_SIZE, check_size
from ..base.output import OutputFile
from ..face import Face
from ..formats.face_files import read_face
from ..formats.wav import write_wav
from ..studio import Studio

OUTPUT_SUFFIXES = (".mp4", ".gif", ".wav", ".fap", ".glb")
#: Longest speech a clip may hold, s: an hour of 30 fps video is about 45
#: minutes of rendering at 512² on two cores (the 100,000-character limit on
#: the text does not bound it: a character may take a second to say).
MAX_SECONDS = 3600.0


@dataclass(frozen=True)
class SpeakRequest:
    """The face of the FDP file ``face`` (or a face) saying ``text`` into each of ``outs``."""

    face: str | Path | Face
    text: str | bytes
    outs: tuple[str | Path, ...]
    voice: str = "en-us"
    rate: float = 175
    expression: str | None = None
    fps: float = 30.0
    size: int = 512
    view: str = "front"
    seed: int = 0
    force: bool = False
    max_seconds: float | None = None  #: default MAX_SECONDS


@dataclass(frozen=True)
class SpeechClip:
    """What :func:`write_speech` made."""

    files: tuple[Path, ...]
    frames: int
    duration: float  #: s of audio
    phonemes: int


def parse_expression(text: str | None) -> tuple[int, int] | None:
    """``joy:30`` (name, MPEG-4 intensity 0..63; ``joy`` alone is 63) -> (number, intensity)."""
    from ..animation.faps import expression_number

    if text is None or not str(text).strip():
        return None
    name, _, level = str(text).partition(":")
    number = expression_number(name.strip())
    try:
        value = float(level) if level.strip() else 63.0
    except ValueError:
        raise StudioError(f"expression {text!r}: write name:intensity, e.g. joy:30 (intensity 0..63)") from None
    if not np.isfinite(value) or not 0 <= value <= 63:
        raise StudioError(f"expression intensity must be 0..63, not {level!r}")
    return number, int(round(value))


def check_outputs(outs, force: bool = False) -> tuple[OutputFile, ...]:
    """Output files, each with a known suffix, no two alike, new (or ``force``)."""
    targets = tuple(OutputFile(o, force, OUTPUT_SUFFIXES) for o in outs)
    if not targets:
        raise StudioError("give an output: clip.mp4, clip.gif, speech.wav, track.fap or clip.glb")
    if len({t.path.resolve() for t in targets}) != len(targets):
        raise StudioError("the same output is given twice")
    return targets


def write_speech(studio, face_path, text, outs, voice: str = "en-us", rate_wpm: int = 175,
                 expression: str | None = None, fps: float = 30.0, size: int = 512, view: str = "front",
                 seed: int = 0, progress=None, force: bool = False, max_seconds: float = MAX_SECONDS) -> SpeechClip:
    """Make a face say a text; write each of ``outs`` (by suffix).

    Parameters
    ----------
    face_path : path or Face
        An FDP file from any generator, or a face.
    text : str or bytes (UTF-8)
    outs : list of path
        .mp4 (video and sound), .gif, .wav, .fap (the FAP track), .glb
        (animated glTF, no sound).
    expression : str, optional
        ``name:intensity`` held while speaking, e.g. ``joy:30``.
    progress : callable, optional
        ``progress(total)`` -> a bar with ``update(n)`` and ``close()``.
    force : bool
        Replace existing output files (otherwise they are refused).
    max_seconds : float
        Refuse texts that take longer to say.

    All outputs appear together when every one is made, or none does.
    """
    from ..animation.faps import check_track, load_visemes
    from ..render.renderer import VIEWS
    from ..speech.track import SpeechStyle, speech_track
    from ..speech.tts import synthesize

    targets = check_outputs(outs, force)
    paths = tuple(t.path for t in targets)
    held = parse_expression(expression)
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise StudioError(f"fps must be a number, not {fps!r}") from None
    if not np.isfinite(fps) or not 1 <= fps <= 120:
        raise StudioError(f"fps must be 1 to 120, not {fps!r}")
    size = check_size(size, maximum=MAX_CLIP_SIZE)
    if view not in VIEWS:
        raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
    if {p.suffix.lower() for p in paths} & {".mp4", ".gif"}:  # the GL context is made while the rig is built
        studio.context.renderer.warm_up(size, antialias=False)
    speech = synthesize(text, voice, rate_wpm)
    if speech.duration > max_seconds:
        raise StudioError(f"the text takes {speech.duration:.0f} s to say; a clip holds at most {max_seconds:g} s")
    face = face_path if isinstance(face_path, Face) else read_face(face_path, studio.context)
    track = speech_track(speech.phonemes, speech.sample_rate, speech.duration, fps, load_visemes(),
                         SpeechStyle(expression=held, seed=seed), audio=speech.audio)
    check_track(track, "speech track")
    animator = face.animator
    suffixes = {p.suffix.lower() for p in paths}
    # the rig states: solved frame by frame as one animated output is drawn
    # (overlapping with the drawing), or once for several (about 1 kB a frame)
    animated = suffixes & {".mp4", ".gif", ".glb"}
    states = animator.states(track) if len(animated) == 1 else list(animator.states(track)) if animated else []
    with contextlib.ExitStack() as stack:
        temporaries = [stack.enter_context(t.writing()) for t in targets]
        wav = targets[0].scratch(".wav")  # beside the outputs: a killed run's is removed by the next
        stack.callback(remove_tree, wav)
        if ".mp4" in suffixes:
            # the clip's sound: padded with silence to the end of the last frame,
            # so the two streams are of one length
            padded = int(round(len(track) * speech.sample_rate / fps))
            write_wav(wav, np.pad(speech.audio, (0, max(padded - len(speech.audio), 0))), speech.sample_rate)
        for p, tmp in zip(paths, temporaries):
            suffix = p.suffix.lower()
            if suffix == ".wav":
                write_wav(tmp, speech.audio, speech.sample_rate)
            elif suffix == ".fap":
                from ..formats.fap_file import write_fap

                write_fap(tmp, track)
            elif suffix == ".glb":
                from ..formats.gltf import write_animated_glb

                write_animated_glb(tmp, animator, states, fps, face.appearance)
            else:
                from .animate import write_clip_frames

                write_clip_frames(tmp, face, states, fps, view, size, progress, len(track),
                                  audio_path=wav if suffix == ".mp4" else None)
    written = list(paths)
    return SpeechClip(tuple(written), len(track), speech.duration, len(speech.phonemes))


def run(studio: Studio, request: SpeakRequest, progress=None) -> SpeechClip:
    """:func:`write_speech` for a request."""
    r = request
    return write_speech(studio, r.face, r.text, r.outs, r.voice, r.rate, r.expression, r.fps, r.size, r.view,
                        r.seed, progress=progress, force=r.force,
                        max_seconds=MAX_SECONDS if r.max_seconds is None else r.max_seconds)
