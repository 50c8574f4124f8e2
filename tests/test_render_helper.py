"""Still pictures drawn by a helper process (studio/render/helper.py): the same
bytes as the GL thread draws, the helper gone with its command, and a helper
that dies reported in one line. Each case runs in a fresh interpreter, as a
command does (the helper is forked: never from the test process)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from studio import cli

ROOT = Path(__file__).resolve().parents[1]
WORDS = ["random", "--count", "2", "--seed", "5", "--size", "64", "--formats", "fdp,png"]

pytestmark = pytest.mark.render


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_helper_draws_the_same_bytes_and_leaves_with_its_command(tmp_path, capsys):
    proc = subprocess.run([sys.executable, "-m", "studio.cli", "--verbose", *WORDS, "--out", str(tmp_path / "h")],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    started = re.search(r"drawn by a helper process \(pid (\d+)\)", proc.stderr)
    assert started, proc.stderr[-2000:]
    with pytest.raises(ProcessLookupError):  # reaped: not even a zombie is left
        os.kill(int(started.group(1)), 0)
    # the same command in this process, on its GL thread
    assert cli.main([*WORDS, "--out", str(tmp_path / "t")]) == 0
    helper, thread = _files(tmp_path / "h"), _files(tmp_path / "t")
    assert sorted(helper) == sorted(thread) and "contact_sheet.png" in helper
    assert helper == thread


def test_a_helper_that_dies_is_reported_in_one_line(tmp_path):
    code = """
import os, signal, sys
import numpy as np
from studio.base.errors import StudioError
from studio.render import helper
from studio.render.renderer import default_renderer

helper.allow_helper()
renderer = default_renderer()
renderer.warm_up(64)
running = helper.helper(64, 4, False)
assert running is not None and running.alive
os.kill(running.pid, signal.SIGKILL)
try:
    renderer.render(renderer._mesh.vertices, size=64)
except StudioError as exc:
    print("error:", exc)
# then this process draws itself
print("drawn:", renderer.render(renderer._mesh.vertices, size=64).color.shape)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert lines[0] == "error: the render helper process stopped (killed by signal 9)"
    assert lines[1] == "drawn: (64, 64, 3)"


def test_a_clip_drawn_by_the_helper_is_the_one_the_gl_thread_draws(tmp_path, random_sets):
    from studio.animation.track import FapTrack
    from studio.formats.fap_file import write_fap
    from studio.formats.fdp_file import write_fdp_file

    face = write_fdp_file(tmp_path / "anna.fdp.json", random_sets[2])
    track = FapTrack.empty(4, 25.0)
    track.values[:, 3] = [0, 200, 400, 600]  # the jaw opening
    track.values[:, 12] = track.values[:, 13] = [0, 50, 100, 150]  # lip corners up
    fap = write_fap(tmp_path / "clip.fap", track)
    words = ["animate", str(face), "--fap", str(fap), "--size", "96"]
    for antialias in ([], ["--antialias"]):  # the fast frame sequence, and the still renderer
        tag = "a" if antialias else "f"
        proc = subprocess.run([sys.executable, "-m", "studio.cli", "--verbose", *words, *antialias,
                               "--out", str(tmp_path / f"h{tag}")], cwd=ROOT, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0 and "drawn by a helper process" in proc.stderr, proc.stderr[-2000:]
        assert cli.main([*words, *antialias, "--out", str(tmp_path / f"t{tag}")]) == 0
        helper, thread = _files(tmp_path / f"h{tag}"), _files(tmp_path / f"t{tag}")
        assert len([n for n in helper if n.endswith(".png")]) == 4 and helper == thread


def test_a_spawned_helper_draws_what_this_process_draws():
    """The app's helper is a new interpreter, not a fork: the same pictures."""
    code = """
import sys
import numpy as np
from studio.render import helper
from studio.render.renderer import default_renderer

helper.allow_helper(spawn=True)
helper.start_helper(96)
renderer = default_renderer()
v = renderer._mesh.vertices
remote = helper.helper(96, 4, False)
assert remote is not None and remote._process is not None  # spawned
drawn = [renderer.render(v, view, 96).color for view in ("front", "three_quarter")]
with renderer.sequence("front", 96) as seq:
    frame = seq.render(v)
remote.stop()
helper.allow_helper(False)
local = [renderer.render(v, view, 96).color for view in ("front", "three_quarter")]
with renderer.sequence("front", 96) as seq:
    local_frame = seq.render(v)
print(all(np.array_equal(a, b) for a, b in zip(drawn, local)), np.array_equal(frame, local_frame))
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["True", "True"]
