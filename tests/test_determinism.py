"""Byte-identical output for the same input in any process, pictures included.

The same seed must give the same files (README). A picture used to change by
a grey level in 1 to 3 pixels from one process to another: pyrender bound the
scene's lights and drew the face's parts in the order of sets of nodes, i.e.
of their memory addresses, and the shader's sum over the lights rounds with
that order (the studio's own GL layer now draws in one fixed order). The
commands are run twice here in fresh processes and their outputs compared
byte for byte; the unit tests re-upload meshes and misalign the input arrays
in one process, where the addresses and alignments differ from call to call.
"""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from studio.animation.track import FapTrack
from studio.formats.fap_file import read_fap, write_fap
from studio.render.renderer import FaceRenderer

from test_speech import HAVE_ESPEAK

pytestmark = pytest.mark.render

GALLERY = Path(__file__).resolve().parents[1] / "gallery"
#: Frames of the demo clip animated in the subprocess test (kept short for speed).
CLIP_FRAMES = 8


def _files(path: Path) -> dict[str, bytes]:
    """Every file under a folder (or the file itself) by relative name."""
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _assert_same_files(first: Path, second: Path) -> None:
    a, b = _files(first), _files(second)
    assert a and a.keys() == b.keys()
    different = [name for name in a if a[name] != b[name]]
    assert not different, f"differ between two processes: {different}"


def _cli(cwd: Path, *args) -> None:
    done = subprocess.run([sys.executable, "-m", "studio.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]


# --- the commands, each twice in fresh processes ----------------------------

def _jobs(face: Path, fap: Path) -> dict[str, tuple[str, list]]:
    """Command name -> (output name, arguments with ``{out}`` for the output)."""
    jobs = {
        "identikit": ("out", ["identikit", "--set", "nose_length=70%", "--out", "{out}"]),
        "caricature": ("out", ["caricature", face, "--factor", "1.5", "--out", "{out}"]),
        "expression": ("joy.png", ["expression", face, "joy", "--out", "{out}"]),
        "animate": ("frames", ["animate", face, "--fap", fap, "--out", "{out}", "--size", "256"]),
    }
    if HAVE_ESPEAK:
        jobs["speak"] = ("x.gif", ["speak", face, "Papa bought a map.", "--out", "{out}", "--size", "128"])
    return jobs


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Outputs of every command, run twice each (two fresh processes apiece).

    The processes start a few at a time (each spends most of its ~10 s
    building the face database and models). The two runs of a command write
    to folders whose paths differ in length, which shifts what the process
    allocates: what a memory layout can change shows more readily.
    """
    root = tmp_path_factory.mktemp("determinism")
    places = [root / "a", root / "second_run_in_a_longer_folder"]
    for place in places:
        place.mkdir()

    def random(place):
        _cli(place, "random", "--count", "2", "--seed", "3", "--size", "256", "--out", place / "crowd")

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(random, places))
    face = places[0] / "crowd" / "face_0001" / "face_0001.fdp.json"
    fap = root / "short.fap"
    track = read_fap(GALLERY / "demo_clip.fap")
    n = CLIP_FRAMES
    write_fap(fap, FapTrack(track.fps, track.values[:n], track.visemes[:n], track.expressions[:n], track.name))

    jobs = _jobs(face, fap)
    work = [(place, name, [str(place / name / out) if a == "{out}" else str(a) for a in args])
            for name, (out, args) in jobs.items() for place in places]
    for place, name, _ in work:
        (place / name).mkdir()
    with ThreadPoolExecutor(3) as pool:
        for result in [pool.submit(_cli, place, *args) for place, _, args in work]:
            result.result()
    outputs = {"random": [place / "crowd" for place in places]}
    for name, (out, _) in jobs.items():
        outputs[name] = [place / name / out for place in places]
    return outputs


@pytest.mark.slow
@pytest.mark.parametrize("command", ["random", "identikit", "caricature", "expression", "animate",
                                     pytest.param("speak", marks=pytest.mark.skipif(
                                         not HAVE_ESPEAK, reason="libespeak-ng1 is not installed"))])
def test_a_command_gives_byte_identical_files_in_two_processes(runs, command):
    first, second = runs[command]
    if command in ("random", "identikit", "caricature"):
        assert list(first.rglob("*.png"))  # the pictures are part of the comparison
    if command == "animate":
        assert len(list(first.glob("*.png"))) == CLIP_FRAMES
    _assert_same_files(first, second)


# --- one process: rebuilt scenes, misaligned inputs -------------------------

def _misaligned(a: np.ndarray, offset: int) -> np.ndarray:
    """A copy of a float64 array in a bytes buffer, ``offset`` bytes past its start
    (8-byte aligned as float64 needs; 8, 24, 40 or 56 are not 16-, 32- or 64-byte
    aligned, 16 not 32-byte aligned)."""
    buffer = bytearray(a.nbytes + 64)
    view = np.frombuffer(buffer, dtype=np.float64, count=a.size, offset=offset).reshape(a.shape)
    view[...] = a
    return view


@pytest.fixture(scope="module")
def face_vertices(studio):
    return np.asarray(studio.random_faces(2, seed=3)[1].vertices, dtype=np.float64)


@pytest.mark.slow
def test_reuploaded_meshes_and_misaligned_vertices_render_the_same_pixels(mesh, fdps, face_vertices):
    renderer = FaceRenderer(mesh, fdps)
    reference = renderer.render(face_vertices, "front", 256).color
    for offset in (8, 16, 24, 40, 56, 8):
        vertices = _misaligned(face_vertices, offset)
        assert vertices.ctypes.data % 16 == offset % 16
        # a cut above the head keeps every triangle but uploads a new mesh
        again = renderer.render(vertices, "front", 256, cut_above_y=1e6).color
        assert np.array_equal(again, reference), f"offset {offset}: {(again != reference).any(axis=2).sum()} pixels"
    # the uploaded mesh, its moving buffer rewritten from misaligned vertices
    assert np.array_equal(renderer.render(_misaligned(face_vertices, 24), "front", 256).color, reference)
    # another renderer, which uploads its own mesh
    assert np.array_equal(FaceRenderer(mesh, fdps).render(_misaligned(face_vertices, 40), "front", 256).color,
                          reference)


def test_misaligned_vertices_give_the_same_normals_and_frames(mesh, fdps, face_vertices):
    renderer = FaceRenderer(mesh, fdps)
    _, normals, colors = renderer.surface(face_vertices)
    moved = face_vertices + np.array([0.0, 0.5, 0.0]) * np.linspace(0, 1, len(face_vertices))[:, None]
    with renderer.sequence("front", 128) as sequence:
        frames = [sequence.render(v) for v in (face_vertices, moved)]
        for offset in (8, 16, 24, 40, 56):
            _, n, c = renderer.surface(_misaligned(face_vertices, offset))
            assert n.tobytes() == normals.tobytes() and c.tobytes() == colors.tobytes()
            again = list(sequence.frames(_misaligned(v, offset) for v in (face_vertices, moved)))
            assert all(np.array_equal(a, b) for a, b in zip(again, frames))
