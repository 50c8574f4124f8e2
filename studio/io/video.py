"""Writing rendered frames: MP4 (H.264, optional AAC audio), GIF, or a PNG folder.

MP4 goes through the ffmpeg binary that the ``imageio-ffmpeg`` package ships
(run as a separate program, fed raw frames on a pipe; H.264 there is libx264). Frames arrive one at a
time, so memory stays bounded however long the clip.
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
from PIL import Image

from ..errors import StudioError
from .atomic import atomic_dir, atomic_path

VIDEO_SUFFIXES = (".mp4", ".gif")
#: libx264's speed preset: "veryfast" takes about half the encoding time of
#: the default "medium" for a slightly larger file at the same quality (CRF 23).
X264_PRESET = "veryfast"


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int],
              audio_path: str | Path | None = None) -> Path:
    """Encode RGB frames (H, W, 3) uint8 as H.264 MP4 (with AAC audio if given), atomically.

    Frames are piped raw to ffmpeg as they come, so memory stays bounded.
    Odd sizes are padded by one pixel (4:2:0 video needs even sides).
    """
    import imageio_ffmpeg

    path = Path(path)
    width, height = int(size[0]), int(size[1])
    with atomic_path(path) as tmp:
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{float(fps):g}", "-i", "-"]
        if audio_path is not None:
            cmd += ["-i", str(audio_path), "-c:a", "aac", "-shortest"]
        cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", X264_PRESET,
                "-pix_fmt", "yuv420p",
                "-movflags", "+faststart", "-f", "mp4", str(tmp)]
        with tempfile.TemporaryFile() as log, \
                subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log) as proc:
            try:
                for frame in frames:
                    frame = np.ascontiguousarray(frame, dtype=np.uint8)
                    if frame.shape != (height, width, 3):
                        raise StudioError(f"frame of shape {frame.shape}, expected ({height}, {width}, 3)")
                    proc.stdin.write(frame.tobytes())
            except BrokenPipeError:
                pass  # ffmpeg stopped: its message is in the log
            except BaseException:
                proc.kill()
                raise
            finally:
                try:
                    proc.stdin.close()
                except BrokenPipeError:
                    pass
            code = proc.wait()
            if code != 0:
                log.seek(0)
                lines = log.read().decode("utf-8", "replace").strip().splitlines()
                raise StudioError(f"ffmpeg could not write {path.name}: {lines[-1] if lines else f'exit code {code}'}")
    return path


def write_gif(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> Path:
    """An animated GIF. Frame delays are whole 1/100 s, spread so the clip keeps time."""
    path = Path(path)
    images = [Image.fromarray(f).convert("P", palette=Image.ADAPTIVE, colors=255) for f in frames]
    if not images:
        raise StudioError("no frames to write")
    ideal = 100.0 / fps
    delays, clock = [], 0.0
    for k in range(len(images)):
        nxt = round((k + 1) * ideal)
        delays.append(max(1, int(nxt - clock)) * 10)
        clock = nxt
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=delays, loop=0)
    return path


def write_frames(folder: str | Path, frames: Iterable[np.ndarray]) -> Path:
    """PNG frames ``frame_00000.png`` ... into a folder (staged, then renamed)."""
    folder = Path(folder)
    with atomic_dir(folder) as stage:
        for k, frame in enumerate(frames):
            Image.fromarray(frame).save(stage / f"frame_{k:05d}.png")
    return folder


def write_clip(out: str | Path, frames: Iterator[np.ndarray], fps: float, size: int,
               audio_path: str | Path | None = None) -> Path:
    """Write frames to ``out`` by its suffix: .mp4, .gif, or no suffix (a frames folder)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".mp4":
        return write_mp4(out, frames, fps, (size, size), audio_path)
    if suffix == ".gif":
        return write_gif(out, frames, fps)
    if suffix:
        raise StudioError(f"output {out.name}: use .mp4, .gif, or a folder name for PNG frames")
    return write_frames(out, frames)
