"""Writing rendered frames: MP4 (H.264, optional AAC audio), GIF, or a PNG folder.

MP4 goes through the ffmpeg binary that the ``imageio-ffmpeg`` package ships
(run as a separate program, fed raw frames on a pipe; H.264 there is libx264). GIF
blocks are written here, with Pillow's quantizer and LZW encoder. Frames arrive one at a
time, so memory stays bounded however long the clip.
"""

from __future__ import annotations

import struct
import subprocess
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
from PIL import Image

from ..base.errors import StudioError
from ..base.atomic import atomic_path
from .png import save_png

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
    """Write RGB frames as an animated GIF that loops forever, atomically.

    Each frame gets its own adaptive palette (255 colours) and is written to
    disk as it arrives, so memory stays bounded however long the clip.

    Parameters
    ----------
    path : str or Path
        The ``.gif`` to write; it appears whole or not at all.
    frames : iterable of ndarray
        RGB frames, each (H, W, 3) uint8, all the same size.
    fps : float
        Frame rate. Delays are whole 1/100 s, spread so the clip keeps time
        (at 30 fps: 3, 3, 4, 3, 3, 4, ... hundredths).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    StudioError
        If there are no frames, sizes differ, or ``fps`` is not positive.

    Notes
    -----
    A run of identical consecutive frames is written once with their delays
    summed (as Pillow's ``save_all`` did), so the frame count read back can
    be lower than the count written when the picture holds still.
    """
    path = Path(path)
    if not fps > 0:
        raise StudioError(f"frame rate {fps} must be positive")
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise StudioError("no frames to write")
    with atomic_path(path) as tmp, open(tmp, "wb") as fp:
        gif = _GifStream(fp, fps)
        gif.add(first)
        del first  # the caller's first frame need not live for the whole clip
        for frame in frames:
            gif.add(frame)
        gif.close()
    return path


#: GIF89a block introducers and the largest value of a 16-bit field.
_EXTENSION, _IMAGE, _TRAILER = b"!", b",", b";"
_U16_MAX = 0xFFFF
#: LZW minimum code size: Pillow's GIF encoder codes 8-bit indices whatever
#: the colour table's size, which the format allows.
_LZW_BITS = 8


def _gif_delays(fps: float) -> Iterator[int]:
    """Frame delays in 1/100 s: frame k (from 0) ends at round((k + 1) * (100 / fps)).

    Yields
    ------
    int
        The next frame's delay, at least 1 (a 0 delay leaves the timing to
        the viewer).
    """
    ideal, clock, k = 100.0 / fps, 0, 0
    while True:
        k += 1
        end = round(k * ideal)
        yield max(1, int(end - clock))
        clock = end


def _colour_table(palette: bytes) -> tuple[bytes, int]:
    """A palette plus one spare entry, padded to a GIF colour table.

    Returns ``(table, size)``: the table holds 2 ** (size + 1) RGB entries,
    the smallest power of two that fits the palette's colours (3 bytes each)
    and the spare entry, which frames use as their transparent index.
    """
    colours = len(palette) // 3 + 1
    size = max(0, (colours - 1).bit_length() - 1)
    return palette + bytes(3 * (2 ** (size + 1)) - len(palette)), size


def _quantize(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One RGB frame (H, W, 3) uint8 as (indices (H, W) uint8, palette (N, 3) uint8).

    An adaptive palette of at most 255 colours, so index N is free.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise StudioError(f"frame of shape {frame.shape} and type {frame.dtype}, expected (H, W, 3) uint8")
    image = Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE, colors=255)
    palette = np.array(image.getpalette("RGB"), dtype=np.uint8).reshape(-1, 3)
    return np.asarray(image), palette


def _lzw(indices: np.ndarray) -> bytes:
    """Pillow's GIF (LZW) coding of indices (H, W) uint8: the length-prefixed
    sub-blocks, without the minimum-code-size byte or the terminator."""
    return Image.fromarray(np.ascontiguousarray(indices)).tobytes("gif", "L", _LZW_BITS, 0)


class _GifStream:
    """Writes GIF89a blocks to an open binary file as frames are added.

    The header (logical screen, the first frame's palette as the global
    colour table, a NETSCAPE2.0 loop-forever extension) goes out with the
    first frame. Later frames cover only the box of pixels whose colour
    changed, and inside it mark unchanged pixels transparent (the previous
    frame shows through, so the picture is the same), which codes smaller.
    A frame with no change only lengthens the previous frame's delay, so each
    frame is held until the next arrives. Memory: the last picture, (H, W)
    uint32, and one encoded frame.
    """

    def __init__(self, fp, fps: float) -> None:
        self._fp = fp
        self._delays = _gif_delays(fps)
        self._shape: tuple[int, int] | None = None  # (H, W)
        self._global: bytes | None = None
        self._shown: np.ndarray | None = None  # the picture so far, 0xRRGGBB (H, W) uint32
        self._pending: list | None = None  # [image block bytes, delay, transparent index or None]

    def add(self, frame: np.ndarray) -> None:
        """Quantize, compare and encode one RGB frame (H, W, 3) uint8."""
        indices, palette = _quantize(frame)
        delay = next(self._delays)
        table, bits = _colour_table(palette.tobytes())
        # Each pixel's colour as one 0xRRGGBB integer: palettes differ from
        # frame to frame, so changes are found by colour, not by index.
        colours = (palette.astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], dtype=np.uint32))[indices]
        if self._shape is None:
            self._start(indices.shape, table, bits)
            block, transparent = self._image(indices, (0, 0), table, bits), None
        else:
            if indices.shape != self._shape:
                raise StudioError(f"frame of size {indices.shape[1]}x{indices.shape[0]}, "
                                  f"expected {self._shape[1]}x{self._shape[0]}")
            changed = colours != self._shown
            rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
            pending = self._pending
            if not rows.size:
                if pending[1] + delay <= _U16_MAX:
                    pending[1] += delay
                    return
                # A delay field is 16 bits: a very long hold becomes a second,
                # fully transparent one-pixel frame.
                rows = cols = np.zeros(1, dtype=np.intp)
            top, bottom, left, right = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            transparent = len(palette)
            box = np.where(changed[top:bottom, left:right], indices[top:bottom, left:right], transparent)
            block = self._image(box.astype(np.uint8), (int(left), int(top)), table, bits)
        self._flush()
        self._shown = colours
        self._pending = [block, delay, transparent]

    def close(self) -> None:
        """Write the last frame and the trailer."""
        self._flush()
        self._fp.write(_TRAILER)

    def _start(self, shape: tuple[int, int], table: bytes, bits: int) -> None:
        height, width = shape
        if max(width, height) > _U16_MAX:
            raise StudioError(f"frame of size {width}x{height}: a GIF is at most {_U16_MAX} pixels a side")
        # Packed fields: global table present, 8 bits per primary, table size.
        screen = struct.pack("<6sHHBBB", b"GIF89a", width, height, 0x80 | 0x70 | bits, 0, 0)
        loop = _EXTENSION + b"\xff\x0bNETSCAPE2.0" + struct.pack("<BBHB", 3, 1, 0, 0)  # 0 loops: forever
        self._fp.write(screen + table + loop)
        self._shape, self._global = shape, table

    def _image(self, indices: np.ndarray, offset: tuple[int, int], table: bytes, bits: int) -> bytes:
        """An image descriptor (with a local colour table unless it is the
        global one), then the LZW data of indices (h, w) at offset (x, y)."""
        height, width = indices.shape
        if table == self._global:
            flags, table = 0, b""
        else:
            flags = 0x80 | bits  # a local colour table, not interlaced
        descriptor = _IMAGE + struct.pack("<HHHHB", *offset, width, height, flags)
        return descriptor + table + bytes([_LZW_BITS]) + _lzw(indices) + b"\0"

    def _flush(self) -> None:
        if self._pending is None:
            return
        block, delay, transparent = self._pending
        # Graphic control extension: disposal 1 (keep the frame, so the next
        # one's transparent pixels show it), the delay, the transparent index.
        packed = 1 << 2 | (transparent is not None)
        control = _EXTENSION + struct.pack("<BBBHBB", 0xF9, 4, packed, delay, transparent or 0, 0)
        self._fp.write(control + block)
        self._pending = None


def write_frames(folder: str | Path, frames: Iterable[np.ndarray]) -> Path:
    """PNG frames ``frame_00000.png`` ... into an existing folder (a command
    stages it: see :mod:`studio.base.output`)."""
    folder = Path(folder)
    for k, frame in enumerate(frames):
        save_png(frame, folder / f"frame_{k:05d}.png")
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
