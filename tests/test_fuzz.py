"""Every parser, fuzzed briefly (``scripts/fuzz.py`` runs 10,000 cases per target):
mutated files are accepted or rejected with a one-line StudioError, never crash."""

from __future__ import annotations

import pytest

from fuzzing import fuzz, targets

#: Cases per target in the test suite (a few seconds each).
CASES = 150

TARGETS = {t.name: t for t in targets()}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_parser_survives_mutated_files(name, tmp_path):
    outcome = fuzz(TARGETS[name], CASES, tmp_path)
    assert outcome.cases == CASES
    assert not outcome.crashes, outcome.crashes[:3]
    assert outcome.rejected > 0  # the mutations do reach the checks


def test_every_parser_is_a_target():
    """FDP files, .fap files, rules and data files, landmark files, images, meshes."""
    names = set(TARGETS)
    for needed in ("fdp", "fdp_provenance", "speech_text", "output_marker", "photo_sizes", "fap", "trajectory", "landmarks_pts", "landmarks_json", "photo", "skin_texture",
                   "mesh_archive", "rules_identikit", "rules_measures", "rules_proportions", "data_phonemes",
                   "data_muscles", "data_feature_points"):
        assert needed in names


# --- crashes the fuzzer found, kept as regression tests --------------------------
def _write(tmp_path, name, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("damage", [lambda d: b"not an archive", lambda d: d[:200], lambda d: d[: len(d) // 2]])
def test_damaged_mesh_archives_are_rejected(tmp_path, damage):
    from studio.base.errors import DataFileError
    from studio.generic.mesh import load_generic_mesh

    data = damage(TARGETS["mesh_archive"].seeds[0])
    with pytest.raises(DataFileError, match="archive|damaged"):
        load_generic_mesh.__wrapped__(str(_write(tmp_path, "m.npz", data)))


def test_mesh_archive_indices_are_checked(tmp_path):
    import io

    import numpy as np

    from studio.base.errors import DataFileError
    from studio.generic.mesh import load_generic_mesh

    arrays = dict(np.load(io.BytesIO(TARGETS["mesh_archive"].seeds[0])))
    arrays["faces"] = arrays["faces"] + 10  # corners past the last vertex
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with pytest.raises(DataFileError, match="'faces' has indices outside"):
        load_generic_mesh.__wrapped__(str(_write(tmp_path, "m.npz", buf.getvalue())))


def test_action_unit_joints_must_be_a_list_of_names(tmp_path):
    from studio.animation.fit import load_action_units
    from studio.base.errors import DataFileError
    from studio.base.paths import generic_face_dir

    text = (generic_face_dir() / "action_units.toml").read_text()
    bad = text.replace('joints = ["upper_lids"]', "joints = 1.5", 1)
    with pytest.raises(DataFileError, match="joints must be"):
        load_action_units.__wrapped__(str(_write(tmp_path, "au.toml", bad.encode())))


def test_actuator_direction_must_be_numbers(tmp_path):
    from studio.animation.muscles import load_actuators
    from studio.base.errors import DataFileError
    from studio.base.paths import generic_face_dir

    text = (generic_face_dir() / "actuators.toml").read_text()
    for value in ("[{a = 1}, {a = 1}, {a = 1}]", "[1e308, 1e308, 1e308]", "[true, 0, 0]"):
        bad = text.replace("direction = [1.0, 0.0, 0.0]", f"direction = {value}", 1)
        with pytest.raises(DataFileError, match="direction must be three finite numbers"):
            load_actuators.__wrapped__(str(_write(tmp_path, "act.toml", bad.encode())))


def test_fap_whole_numbers_beyond_a_c_long_are_rejected(tmp_path):
    from studio.base.errors import DataFileError
    from studio.formats.fap_file import read_fap

    text = TARGETS["fap"].seeds[0].decode()
    lines = text.splitlines()
    # the first frame's data line: a viseme code no C long holds
    for k, line in enumerate(lines[1:], 1):
        tokens = line.split()
        if len(tokens) > 4 and not line.startswith("#") and k % 2 == 0:
            tokens[1] = "9" * 30
            lines[k] = " ".join(tokens)
            break
    data = "\n".join(lines).encode()
    with pytest.raises(DataFileError):
        read_fap(_write(tmp_path, "t.fap", data))


@pytest.mark.parametrize("kind", ["pts", "json"])
def test_landmarks_far_beyond_any_image_are_rejected(tmp_path, kind):
    import json

    import numpy as np

    from studio.base.errors import StudioError
    from studio.formats.landmark_file import landmarks_document, read_landmarks

    p = np.random.default_rng(0).uniform(10, 200, (68, 2)).round(2).tolist()
    # the outer eye corners far away (written by hand: the writers refuse such points)
    p[36], p[45] = [1e308, 1e308], [-1e308, 1e308]
    if kind == "pts":
        data = ("version: 1\nn_points: 68\n{\n" + "".join(f"{x!r} {y!r}\n" for x, y in p) + "}\n").encode()
    else:
        doc = landmarks_document(np.zeros((68, 2)) + 50 + np.arange(68)[:, None])
        doc["points"] = p
        data = json.dumps(doc).encode()
    with pytest.raises(StudioError, match="beyond"):
        read_landmarks(_write(tmp_path, f"l.{kind}", data))


def test_mesh_archive_with_an_unknown_compression_method(tmp_path):
    from studio.base.errors import DataFileError
    from studio.generic.mesh import load_generic_mesh

    data = bytearray(TARGETS["mesh_archive"].seeds[0])
    assert data[:4] == b"PK\x03\x04"
    data[8:10] = (99).to_bytes(2, "little")  # the first member's compression method (zipfile: not supported)
    central = data.find(b"PK\x01\x02")
    data[central + 10:central + 12] = (99).to_bytes(2, "little")
    with pytest.raises(DataFileError, match="archive|damaged"):
        load_generic_mesh.__wrapped__(str(_write(tmp_path, "m.npz", bytes(data))))


@pytest.mark.parametrize("file, loader, good, bad, message", [
    ("action_units.toml", "studio.animation.fit:load_action_units", 'scans = ["browInnerUp_L", "browInnerUp_R"]',
     "scans = [1, 2]", "unknown ICT expression"),
    ("parts.toml", "studio.calibration.rigid:load_rigid_parts", 'groups = ["sclera_left", "iris_left"]',
     "groups = [7]", "unknown vertex group"),
    ("parts.toml", "studio.calibration.rigid:load_rigid_parts", 'groups = ["sclera_left", "iris_left"]',
     "groups = []", "no vertex groups"),
    ("muscles.toml", "studio.animation.muscles:load_muscles", "weights = [0.5, 0.5]",
     'weights = [[0.5], "x"]', "weights must be finite numbers"),
    ("muscles.toml", "studio.animation.muscles:load_muscles", "offset_mm = [-0.46, 2.91, -0.86]",
     "offset_mm = [1e309, 0, 0]", "offset_mm must be three finite numbers"),
    ("actuators.toml", "studio.animation.muscles:load_actuators", "direction = [1.0, 0.0, 0.0]",
     "direction = [99999999999999999999999999999999999999999, 0, 0]", "direction must be three finite"),
])
def test_data_file_values_of_the_wrong_kind(tmp_path, file, loader, good, bad, message):
    """Crashes the fuzzer found in the data files' loaders: each is now a one-line error."""
    import importlib

    from studio.base.errors import DataFileError
    from studio.base.paths import generic_face_dir

    module, name = loader.split(":")
    load = getattr(importlib.import_module(module), name)
    load = getattr(load, "__wrapped__", load)
    text = (generic_face_dir() / file).read_text()
    assert good in text
    with pytest.raises(DataFileError, match=message):
        load(str(_write(tmp_path, file, text.replace(good, bad, 1).encode())))
