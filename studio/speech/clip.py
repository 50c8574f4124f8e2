"""Speech clips: text -> audio and phonemes -> FAP track -> frames -> files.

One synthesis feeds every output asked for: an MP4 (H.264 + AAC audio), a
GIF (no sound), a WAV, the ``.fap`` track and an animated GLB. Everything is
checked before anything is written, and each file appears whole or not at
all. Frames are rendered and piped to the encoder one at a time, so memory
does not grow with the clip's length.
"""

from __future__ import annotations

import tempfile
import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import StudioError
from ..io.atomic import atomic_path, prepare_output_dir

OUTPUT_SUFFIXES = (".mp4", ".gif", ".wav", ".fap", ".glb")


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


def check_outputs(outs) -> tuple[Path, ...]:
    """Output files, each with a known suffix, no two alike."""
    paths = tuple(Path(o) for o in outs)
    if not paths:
        raise StudioError("give an output: clip.mp4, clip.gif, speech.wav, track.fap or clip.glb")
    for p in paths:
        if p.suffix.lower() not in OUTPUT_SUFFIXES:
            raise StudioError(f"output {p.name}: use .mp4, .gif, .wav, .fap or .glb")
    if len({p.resolve() for p in paths}) != len(paths):
        raise StudioError("the same output is given twice")
    return paths


def write_wav(path: Path, audio: np.ndarray, sample_rate: int) -> None:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(np.ascontiguousarray(audio, dtype="<i2").tobytes())


def write_speech(studio, face_path, text, outs, voice: str = "en-us", rate_wpm: int = 175,
                 expression: str | None = None, fps: float = 30.0, size: int = 512, view: str = "front",
                 seed: int = 0, progress=None) -> SpeechClip:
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
    """
    from ..animation.faps import check_track, load_visemes
    from ..animation.jobs import check_size
    from ..render.renderer import VIEWS
    from .track import SpeechStyle, speech_track
    from .tts import synthesize

    paths = check_outputs(outs)
    held = parse_expression(expression)
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise StudioError(f"fps must be a number, not {fps!r}") from None
    if not np.isfinite(fps) or not 1 <= fps <= 120:
        raise StudioError(f"fps must be 1 to 120, not {fps!r}")
    check_size(size)
    if view not in VIEWS:
        raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
    speech = synthesize(text, voice, rate_wpm)
    from ..face import Face

    face = face_path if isinstance(face_path, Face) else studio.load_face(face_path)
    track = speech_track(speech.phonemes, speech.sample_rate, speech.duration, fps, load_visemes(),
                         SpeechStyle(expression=held, seed=seed))
    check_track(track, "speech track")
    for p in paths:
        prepare_output_dir(p.parent if str(p.parent) else ".")
    animator = face.animator
    suffixes = {p.suffix.lower() for p in paths}
    # the rig states: solved frame by frame as one animated output is drawn
    # (overlapping with the drawing), or once for several (about 1 kB a frame)
    animated = suffixes & {".mp4", ".gif", ".glb"}
    states = animator.states(track) if len(animated) == 1 else list(animator.states(track)) if animated else []
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "speech.wav"
        if ".mp4" in suffixes:
            # the clip's sound: padded with silence to the end of the last frame,
            # so the two streams are of one length
            padded = int(round(len(track) * speech.sample_rate / fps))
            write_wav(wav, np.pad(speech.audio, (0, max(padded - len(speech.audio), 0))), speech.sample_rate)
        for p in paths:
            suffix = p.suffix.lower()
            if suffix == ".wav":
                with atomic_path(p) as t:
                    write_wav(t, speech.audio, speech.sample_rate)
            elif suffix == ".fap":
                from ..io.fap_file import write_fap

                write_fap(p, track)
            elif suffix == ".glb":
                from ..animation.gltf import write_animated_glb

                write_animated_glb(p, animator, states, fps, face.appearance)
            else:
                from ..animation.jobs import write_clip_frames

                write_clip_frames(p, face, states, fps, view, size, progress, len(track),
                                  audio_path=wav if suffix == ".mp4" else None)
            written.append(p)
    return SpeechClip(tuple(written), len(track), speech.duration, len(speech.phonemes))
