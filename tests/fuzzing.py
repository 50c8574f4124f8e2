"""Property-based fuzzing of every parser the studio has (hypothesis).

Each target reads files people bring — FDP files, .fap streams, trajectories,
landmark files, photos, skin textures, the generic mesh archive and every
rules and data file (TOML) — from a valid seed file mutated by hypothesis:
bytes flipped, inserted, deleted, the file cut short, numbers swapped for
extreme ones (NaN, inf, 1e308, -1, huge integers), JSON values replaced by
random JSON, TOML lines dropped, repeated or re-typed. The oracle: a parser
either returns or raises :class:`~studio.base.errors.StudioError` with a one-line,
non-empty message; anything else is a crash.

    .venv/bin/python scripts/fuzz.py [--cases 10000] [--target fdp ...]

runs it (``tests/test_fuzz.py`` runs a short version in the test suite).
"""

from __future__ import annotations

import io
import json
import re
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from studio.base.errors import StudioError
from studio.base.paths import generic_face_dir, rules_dir

EXTREMES = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-320", "1e-300", "-1", "0", "-0",
            "99999999999999999999999", "1" * 4001, "1" * 5001, "1e400", "1.5", "true", "null", '""', "[]", "{}",
            '"\\ud800"']


@dataclass(frozen=True)
class Target:
    """A parser under test: how to run it on bytes, and the valid files it starts from."""

    name: str
    suffix: str
    seeds: tuple[bytes, ...]
    parse: Callable[[Path], object]  #: reads the file at the path
    text: bool = True  #: mutate as text too (numbers, lines, JSON values)


# --- mutations -----------------------------------------------------------------
def _byte_edit(data: bytes, draw) -> bytes:
    if not data:
        return draw(st.binary(max_size=64))
    kind = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "duplicate", "zero"]))
    i = draw(st.integers(0, len(data) - 1))
    if kind == "flip":
        return data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1:]
    if kind == "insert":
        return data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i:]
    if kind == "delete":
        j = draw(st.integers(i, min(len(data), i + 64)))
        return data[:i] + data[j:]
    if kind == "truncate":
        return data[:i]
    if kind == "duplicate":
        j = draw(st.integers(i, min(len(data), i + 256)))
        return data[:j] + data[i:j] + data[j:]
    return data[:i] + b"\x00" * draw(st.integers(1, 8)) + data[i + 1:]


_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _number_edit(data: bytes, draw) -> bytes:
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return data
    a, b = draw(st.sampled_from(spans))
    new = draw(st.sampled_from(EXTREMES)).encode()
    return data[:a] + new + data[b:]


def _line_edit(data: bytes, draw) -> bytes:
    lines = data.split(b"\n")
    if not lines:
        return data
    i = draw(st.integers(0, len(lines) - 1))
    kind = draw(st.sampled_from(["drop", "repeat", "swap", "retype"]))
    if kind == "drop":
        del lines[i]
    elif kind == "repeat":
        lines.insert(i, lines[i])
    elif kind == "swap" and len(lines) > 1:
        j = draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
    elif b"=" in lines[i]:
        key = lines[i].split(b"=", 1)[0]
        lines[i] = key + b"= " + draw(st.sampled_from(EXTREMES + ['"x"', "[1, 2]", "{a = 1}"])).encode()
    return b"\n".join(lines)


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)


def _json_edit(data: bytes, draw) -> bytes:
    try:
        doc = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return data
    paths = []

    def walk(node, path):
        paths.append(path)
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, path + (k,))
        elif isinstance(node, list):
            for k, v in enumerate(node[:6]):
                walk(v, path + (k,))

    walk(doc, ())
    path = draw(st.sampled_from(paths))
    value = draw(_json_values)
    if not path:
        return json.dumps(value).encode()
    node = doc
    for key in path[:-1]:
        node = node[key]
    if draw(st.booleans()) and isinstance(node, dict):
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value
    return json.dumps(doc, allow_nan=True).encode()


_KEY = re.compile(rb'"[^"\\]{1,40}"\s*:\s*[^,{}\[\]]{1,40}')


def _structure_edit(data: bytes, draw) -> bytes:
    """What a hostile JSON file holds: a key twice in one object, nesting far
    deeper than any parser's stack, a lone surrogate escape."""
    kind = draw(st.sampled_from(["duplicate_key", "deep", "surrogate"]))
    if kind == "duplicate_key":
        pairs = [m.span() for m in _KEY.finditer(data)]
        if not pairs:
            return data
        a, b = draw(st.sampled_from(pairs))
        return data[:b] + b", " + data[a:b] + data[b:]
    i = draw(st.integers(0, len(data)))
    if kind == "deep":
        depth = draw(st.sampled_from([100, 5000, 100_000]))
        return data[:i] + b"[" * depth + b"]" * depth + data[i:]
    return data[:i] + draw(st.sampled_from([b'"\\ud800"', b'"\\udfff x"', b'"a\\ud83d"'])) + data[i:]


@st.composite
def mutated(draw, target: Target) -> bytes:
    data = draw(st.sampled_from(target.seeds))
    edits = [_byte_edit] + ([_number_edit, _line_edit, _json_edit, _structure_edit] if target.text else [])
    for _ in range(draw(st.integers(1, 4))):
        data = draw(st.sampled_from(edits))(data, draw)
    return data


# --- targets -------------------------------------------------------------------
def _seed_fdp() -> bytes:
    from studio.formats.fdp_file import fdp_bytes
    from studio.studio import Studio

    face = Studio().random_faces(1, seed=3)[0]
    return fdp_bytes(face.fdps, face.provenance.to_dict(), face.measures, face.appearance)


def _seed_fdp_provenance() -> tuple[bytes, ...]:
    """FDP files of each generator whose provenance the studio reads back."""
    from studio.formats.fdp_file import fdp_bytes
    from studio.studio import Studio

    studio = Studio()
    face = studio.random_faces(1, seed=4)[0]
    made, _ = studio.caricature(face, 1.5)
    twice, _ = studio.caricature(made, 1.2)
    photo = {"name": "photo", "photo": "me.jpg", "landmarks": "file me.pts", "nme": 0.03,
             "yaw_pitch_roll_deg": [10.0, -3.0, 1.0], "texture_from_photo": 0.6,
             "profile": {"photo": "side.jpg", "landmarks": "detected", "yaw_pitch_roll_deg": [70.0, 0.0, 0.0]}}
    identikit = {"name": "identikit", "requests": {"values": {"nose_length": 50.0}, "categories": {"face_shape": "oval"}},
                 "source": "solved", "unmet": [{"request": "nose_length", "wanted": 50.0, "got": 48.0,
                                                "off_by": 2.0, "unit": "mm"}]}
    return tuple(fdp_bytes(f.fdps, g, None, f.appearance)
                 for f, g in ((twice, twice.provenance.to_dict()), (face, photo), (face, identikit)))


def _seed_speech_text() -> tuple[bytes, ...]:
    return ("Papa bought a map of the moon.".encode(), "Café, naïve, 龍.".encode(), b"caf\xe9")


def _speech_text(path: Path):
    from studio.speech.tts import check_text

    return check_text(path.read_bytes())


def _seed_output_marker() -> tuple[bytes, ...]:
    from studio.base.output import _marker_bytes

    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "a.ply").write_bytes(b"ply")
        (Path(tmp) / "sub").mkdir()
        (Path(tmp) / "sub" / "b.png").write_bytes(b"png")
        return (_marker_bytes("calibrate", {"a.ply": Path(tmp) / "a.ply", "sub/b.png": Path(tmp) / "sub" / "b.png"}),)


def _output_marker(path: Path):
    """A folder holding a (mutated) marker and the files a good marker lists:
    an output folder is either the command's own or refused, never a crash."""
    from studio.base.output import MARKER, OutputFolder

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "a.ply").write_bytes(b"ply")
        (folder / "sub").mkdir()
        (folder / "sub" / "b.png").write_bytes(b"png")
        (folder / MARKER).write_bytes(path.read_bytes())
        return OutputFolder(folder, "calibrate")


def _seed_photo_sizes() -> tuple[bytes, ...]:
    """Photos whose sizes detectors cannot take (a 6 KB PNG of 2 megapixels
    with a side of 40,000 aborted MediaPipe): the header says so."""
    from PIL import Image

    out = []
    for size, fmt in (((17000, 40), "PNG"), ((40, 9000), "PNG"), ((3000, 300), "GIF"), ((640, 480), "PNG")):
        buf = io.BytesIO()
        Image.new("L", size).save(buf, format=fmt)
        out.append(buf.getvalue())
    return tuple(out)


def _seed_fap() -> bytes:
    from studio.animation.demo import demo_track
    from studio.formats.fap_file import fap_text

    track = demo_track()
    track.values = track.values[:6]
    track.visemes, track.expressions = track.visemes[:6], track.expressions[:6]
    return fap_text(track).encode()


def _seed_trajectory() -> bytes:
    from studio.formats.trajectory_file import FORMAT

    pts = {"3.1": [[0, 1, 2], [0, 1.5, 2]], "3.3": [[0, 0, 2], [0, 0.2, 2]]}
    return json.dumps({"format": FORMAT, "format_version": 1, "fps": 25, "units": "mm",
                       "points": list(pts), "neutral": [p[0] for p in pts.values()],
                       "frames": [[p[k] for p in pts.values()] for k in range(2)]}).encode()


def _seed_landmarks() -> tuple[bytes, bytes]:
    from studio.formats.landmark_file import landmarks_document, pts_text

    p = np.random.default_rng(0).uniform(10, 200, (68, 2)).round(2)
    return pts_text(p).encode(), json.dumps(landmarks_document(p)).encode()


def _seed_images() -> tuple[bytes, ...]:
    from PIL import Image

    img = Image.fromarray((np.random.default_rng(1).uniform(0, 255, (40, 48, 3))).astype(np.uint8))
    out = []
    for fmt in ("PNG", "JPEG", "BMP"):
        buf = io.BytesIO()
        img.save(buf, format=fmt)
        out.append(buf.getvalue())
    return tuple(out)


def _seed_texture() -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((64, 64, 3), 180, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _seed_mesh_archive() -> bytes:
    """A tiny archive with the generic mesh's layout (a tetrahedron)."""
    arrays = dict(
        vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32),
        faces=np.array([[0, 1, 2, -1], [0, 1, 3, -1], [0, 2, 3, 1]], np.int32),
        uvs=np.array([[0, 0], [1, 0], [0, 1], [1, 1]], np.float32),
        face_uvs=np.array([[0, 1, 2, -1], [0, 1, 3, -1], [0, 2, 3, 1]], np.int32),
        face_material=np.array([0, 0, 1], np.int8),
        materials=np.array(["M_Face", "M_Teeth"]),
        group_names=np.array(["face", "teeth"]), group_ranges=np.array([[0, 2], [3, 3]], np.int64),
        identity_names=np.array(["id0", "id1"]), identity_deltas=np.zeros((2, 4, 3), np.float32),
        expression_names=np.array(["jawOpen"]), expression_deltas=np.zeros((1, 4, 3), np.float32),
        landmarks_multipie68=np.zeros(68, np.int64), group_dummy=np.zeros(1))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _rules_targets() -> list[Target]:
    """Every TOML data file with a loader that takes a path."""
    from studio.animation.blendshapes import load_arkit_shapes
    from studio.animation.fit import load_action_units
    from studio.animation.muscles import load_actuators, load_muscles
    from studio.calibration.rigid import load_rigid_parts
    from studio.generators.identikit_rules import load_identikit_rules
    from studio.generic.feature_points import load_feature_points
    from studio.population.measures import load_measures
    from studio.population.proportions import load_proportions
    from studio.generic.appearance import load_materials, load_paint
    from studio.speech.phonemes import load_phoneme_table

    def uncached(fn):
        return getattr(fn, "__wrapped__", fn)

    table = [
        ("rules_identikit", rules_dir() / "identikit.toml", load_identikit_rules),
        ("rules_measures", rules_dir() / "measures.toml", load_measures),
        ("rules_proportions", rules_dir() / "proportions.toml", load_proportions),
        ("data_phonemes", generic_face_dir() / "phonemes.toml", load_phoneme_table),
        ("data_materials", generic_face_dir() / "materials.toml", load_materials),
        ("data_paint", generic_face_dir() / "materials.toml", load_paint),
        ("data_feature_points", generic_face_dir() / "feature_points.toml", load_feature_points),
        ("data_parts", generic_face_dir() / "parts.toml", load_rigid_parts),
        ("data_action_units", generic_face_dir() / "action_units.toml", load_action_units),
        ("data_muscles", generic_face_dir() / "muscles.toml", load_muscles),
        ("data_actuators", generic_face_dir() / "actuators.toml", load_actuators),
        ("data_arkit", generic_face_dir() / "arkit_blendshapes.toml", load_arkit_shapes),
    ]
    return [Target(name, ".toml", (path.read_bytes(),), lambda p, f=uncached(fn): f(str(p)))
            for name, path, fn in table]


def targets() -> list[Target]:
    """Every parser target, with its seed files."""
    from studio.formats.trajectory_file import read_trajectory
    from studio.generic.mesh import load_generic_mesh
    from studio.formats.fap_file import read_fap
    from studio.formats.fdp_file import read_fdp_file
    from studio.photo.image import read_photo
    from studio.formats.landmark_file import read_landmarks
    from studio.formats.face_files import read_skin_texture

    pts, js = _seed_landmarks()
    mesh_loader = getattr(load_generic_mesh, "__wrapped__", load_generic_mesh)
    return [
        Target("fdp", ".fdp.json", (_seed_fdp(),), read_fdp_file),
        Target("fdp_provenance", ".fdp.json", _seed_fdp_provenance(), read_fdp_file),
        Target("speech_text", ".txt", _seed_speech_text(), _speech_text),
        Target("output_marker", ".json", _seed_output_marker(), _output_marker),
        Target("photo_sizes", ".img", _seed_photo_sizes(), lambda p: read_photo(p), text=False),
        Target("fap", ".fap", (_seed_fap(),), read_fap),
        Target("trajectory", ".json", (_seed_trajectory(),), read_trajectory),
        Target("landmarks_pts", ".pts", (pts,), read_landmarks),
        Target("landmarks_json", ".json", (js,), read_landmarks),
        Target("photo", ".img", _seed_images(), lambda p: read_photo(p), text=False),
        Target("skin_texture", ".png", (_seed_texture(),), read_skin_texture, text=False),
        Target("mesh_archive", ".npz", (_seed_mesh_archive(),), lambda p: mesh_loader(str(p)), text=False),
        *_rules_targets(),
    ]


@dataclass
class Outcome:
    target: str
    cases: int = 0
    accepted: int = 0
    rejected: int = 0
    crashes: list = None  #: (exception repr, input bytes)
    messages: dict = None  #: a sample of rejection messages


def fuzz(target: Target, cases: int, folder: Path) -> Outcome:
    """Run ``cases`` mutated inputs through a target (hypothesis, derandomised:
    the same cases every run; no example database)."""
    outcome = Outcome(target.name, crashes=[], messages={})
    counter = [0]

    @settings(max_examples=cases, database=None, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(mutated(target))
    def run(data: bytes) -> None:
        counter[0] += 1
        path = folder / f"case_{counter[0]}{target.suffix}"
        path.write_bytes(data)
        outcome.cases += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # a warning (overflow, ...) is a crash too
                target.parse(path)
            outcome.accepted += 1
        except StudioError as exc:
            message = str(exc)
            if not message.strip() or "\n" in message:
                outcome.crashes.append((f"StudioError without a one-line message: {message!r}", data))
            else:
                outcome.rejected += 1
                if len(outcome.messages) < 8:
                    outcome.messages.setdefault(message.split(":")[0][:40], message[:160])
        except Exception as exc:  # noqa: BLE001 - any other exception is what we are looking for
            if len(outcome.crashes) < 20:
                outcome.crashes.append((f"{type(exc).__name__}: {exc}"[:300], data))
            else:
                outcome.crashes.append((type(exc).__name__, b""))
        finally:
            path.unlink(missing_ok=True)

    run()
    return outcome


def run_all(cases: int, names: list[str] | None = None) -> list[Outcome]:
    """Fuzz every target (or the named ones)."""
    chosen = [t for t in targets() if not names or t.name in names]
    with tempfile.TemporaryDirectory(prefix="face-studio-fuzz-") as tmp:
        return [fuzz(t, cases, Path(tmp)) for t in chosen]
