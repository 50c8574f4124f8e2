"""`write_gif`: frames stream to disk (bounded memory), the GIF reads back
with the right frames and timing, and it appears whole or not at all."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from studio.base.errors import StudioError
from studio.formats.video import write_gif


def smooth_frames(count: int, height: int, width: int, seed: int = 7, levels: int = 256):
    """A generator of smooth RGB frames (height, width, 3) uint8: windows moving over a
    fixed random-phase colour field, so every frame differs; ``levels`` per
    channel (fewer colours quantize much faster)."""
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0, 2 * np.pi, 3)
    y, x = np.mgrid[0:2 * height, 0:2 * width]
    u, v = x / width, y / height
    field = np.stack([np.sin(3 * u + v + phases[0]), np.cos(2 * v - u + phases[1]),
                      np.sin(2.5 * (u - v) + phases[2])], axis=-1)
    field = np.round(127.5 + 127.5 * field).astype(np.uint8)
    step = 256 // levels
    field = field // step * step + step // 2

    def window(k):
        top, left = (3 * k) % height, (5 * k) % width
        return field[top:top + height, left:left + width].copy()

    # The field is made now, the frames one at a time as they are asked for.
    return (window(k) for k in range(count))


def read_gif(path):
    """(size (W, H), frames as RGB (H, W, 3) uint8, durations in ms)."""
    with Image.open(path) as gif:
        frames, durations = [], []
        for frame in ImageSequence.Iterator(gif):
            frames.append(np.asarray(frame.convert("RGB")))
            durations.append(frame.info["duration"])
        return gif.size, frames, durations


def reference_delays(count: int, fps: float) -> list[int]:
    """The delays (ms) the writer has always used: frame k ends at
    round((k + 1) * 100 / fps) hundredths, each at least one."""
    # Exactly as written before streaming: (k + 1) * (100 / fps), not
    # (k + 1) * 100 / fps, which rounds differently at halves (24 fps, k = 14).
    ideal = 100.0 / fps
    delays, clock = [], 0.0
    for k in range(count):
        end = round((k + 1) * ideal)
        delays.append(max(1, int(end - clock)) * 10)
        clock = end
    return delays


@pytest.mark.parametrize("fps", [30.0, 25.0, 24.0, 29.97])
def test_frames_round_trip(tmp_path, fps):
    count, height, width = 45, 48, 64  # not square: width and height stay apart
    frames = list(smooth_frames(count, height, width))
    path = write_gif(tmp_path / "clip.gif", iter(frames), fps)
    size, decoded, durations = read_gif(path)
    assert size == (width, height)
    assert len(decoded) == count
    assert durations == reference_delays(count, fps)
    assert abs(sum(durations) - 1000 * count / fps) <= 10
    # Each frame reads back as its own 255-colour adaptive quantization, as
    # with Pillow's save_all (the delta coding and transparency lose nothing).
    for got, frame in zip(decoded, frames):
        alone = Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE, colors=255)
        assert np.array_equal(got, np.asarray(alone.convert("RGB")))
    # Per-channel mean absolute error on these fields: 2.4 to 4.1 levels,
    # at most 5.1 in a frame and channel.
    errors = np.array([np.abs(d.astype(int) - f.astype(int)).mean(axis=(0, 1)) for d, f in zip(decoded, frames)])
    assert errors.mean() < 4.5 and errors.max() < 6


def test_held_frames_merge_and_keep_time(tmp_path):
    a, b = smooth_frames(2, 32, 32)
    path = write_gif(tmp_path / "hold.gif", iter([a, a, a, b, b, a]), 30.0)
    _, decoded, durations = read_gif(path)
    delays = reference_delays(6, 30.0)
    assert durations == [sum(delays[:3]), sum(delays[3:5]), delays[5]]
    assert np.array_equal(decoded[0], decoded[2])  # the third picture is the first again
    assert not np.array_equal(decoded[0], decoded[1])


# Runs in a fresh interpreter so that the peak resident size (VmHWM, which
# also counts Pillow's image memory that tracemalloc does not see) belongs
# to this write alone.
_MEMORY_PROBE = textwrap.dedent("""
    import json, sys, tracemalloc
    sys.path.insert(0, sys.argv[1])
    from test_gif_stream import smooth_frames
    from studio.formats.video import write_gif

    def status(key):
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) * 1024 for line in f if line.startswith(key))

    write_gif(sys.argv[2] + ".warm.gif", smooth_frames(2, 256, 256, levels=8), 30.0)  # load the encoders first
    frames = smooth_frames(600, 256, 256, levels=8)  # a 0.75 MiB field; frames come one by one
    try:  # reset the high-water mark to the current size (Linux >= 4.0)
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    rss = status("VmRSS")
    tracemalloc.start()
    write_gif(sys.argv[2], frames, 30.0)
    traced = tracemalloc.get_traced_memory()[1]
    print(json.dumps({"traced": traced, "resident": status("VmHWM") - rss}))
""")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_memory_is_bounded(tmp_path):
    # 600 frames of 256x256 kept as palette images take 600 * 64 KiB = 37.5 MiB
    # (as RGB arrays, 112.5 MiB). Measured with this probe: Pillow's save_all,
    # which kept them, grew the peak resident size by 72 MiB (its images are
    # C memory, invisible to tracemalloc: traced peak 1.2 MiB); streaming,
    # the resident peak grows by under 0.1 MiB and the traced peak is 1.0 MiB
    # (the last picture, one frame's arrays and its code).
    done = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(Path(__file__).parent), str(tmp_path / "m.gif")],
                          capture_output=True, text=True, timeout=300, check=True)
    peak = json.loads(done.stdout)
    assert peak["traced"] < 8 * 2**20
    assert peak["resident"] < 16 * 2**20
    with Image.open(tmp_path / "m.gif") as gif:
        assert gif.n_frames == 600


def test_no_frames_is_an_error_and_writes_nothing(tmp_path):
    with pytest.raises(StudioError, match="no frames to write"):
        write_gif(tmp_path / "empty.gif", iter([]), 30.0)
    assert list(tmp_path.iterdir()) == []


def test_failing_frames_leave_no_file(tmp_path):
    def frames():
        yield from smooth_frames(5, 32, 32)
        raise RuntimeError("renderer failed")

    with pytest.raises(RuntimeError, match="renderer failed"):
        write_gif(tmp_path / "clip.gif", frames(), 30.0)
    assert list(tmp_path.iterdir()) == []  # neither the GIF nor its temporary


def test_failure_keeps_an_existing_file_and_a_wrong_size_is_an_error(tmp_path):
    path = tmp_path / "clip.gif"
    path.write_bytes(b"old clip")
    frames = [*smooth_frames(3, 32, 32), *smooth_frames(1, 32, 33)]
    with pytest.raises(StudioError, match="expected 32x32"):
        write_gif(path, iter(frames), 30.0)
    assert list(tmp_path.iterdir()) == [path]
    assert path.read_bytes() == b"old clip"


def test_same_frames_same_bytes(tmp_path):
    frames = list(smooth_frames(20, 40, 40))
    first = write_gif(tmp_path / "a.gif", iter(frames), 25.0).read_bytes()
    second = write_gif(tmp_path / "b.gif", (f.copy() for f in frames), 25.0).read_bytes()
    assert first == second
    assert first.startswith(b"GIF89a") and first.endswith(b";")
