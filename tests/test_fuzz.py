"""Every parser, fuzzed briefly (``scripts/fuzz.py`` runs 10,000 cases per target):
mutated files are accepted or rejected with a one-line StudioError, never crash."""

from __future__ import annotations

import pytest

from fuzzing import fuzz, targets

#: Cases per target in the test suite (a few seconds each).
CASES = 150

TARGETS = {t.name: t for t in targets()}


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_parser_survives_mutated_files(name, tmp_path):
    outcome = fuzz(TARGETS[name], CASES, tmp_path)
    assert outcome.cases == CASES
    assert not outcome.crashes, outcome.crashes[:3]
    assert outcome.rejected > 0  # the mutations do reach the checks


def test_every_parser_is_a_target():
    """FDP files, .fap files, rules and data files, landmark files, images, meshes."""
    names = set(TARGETS)
    for needed in ("fdp", "fap", "trajectory", "landmarks_pts", "landmarks_json", "photo", "skin_texture",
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
    from studio.errors import DataFileError
    from studio.generic.mesh import load_generic_mesh

    data = damage(TARGETS["mesh_archive"].seeds[0])
    with pytest.raises(DataFileError, match="archive|damaged"):
        load_generic_mesh.__wrapped__(str(_write(tmp_path, "m.npz", data)))


def test_mesh_archive_indices_are_checked(tmp_path):
    import io

    import numpy as np

    from studio.errors import DataFileError
    from studio.generic.mesh import load_generic_mesh

    arrays = dict(np.load(io.BytesIO(TARGETS["mesh_archive"].seeds[0])))
    arrays["faces"] = arrays["faces"] + 10  # corners past the last vertex
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with pytest.raises(DataFileError, match="'faces' has indices outside"):
        load_generic_mesh.__wrapped__(str(_write(tmp_path, "m.npz", buf.getvalue())))


def test_action_unit_joints_must_be_a_list_of_names(tmp_path):
    from studio.animation.fit import load_action_units
    from studio.errors import DataFileError
    from studio.paths import generic_face_dir

    text = (generic_face_dir() / "action_units.toml").read_text()
    bad = text.replace('joints = ["upper_lids"]', "joints = 1.5", 1)
    with pytest.raises(DataFileError, match="joints must be"):
        load_action_units.__wrapped__(str(_write(tmp_path, "au.toml", bad.encode())))


def test_actuator_direction_must_be_numbers(tmp_path):
    from studio.animation.muscles import load_actuators
    from studio.errors import DataFileError
    from studio.paths import generic_face_dir

    text = (generic_face_dir() / "actuators.toml").read_text()
    for value in ("[{a = 1}, {a = 1}, {a = 1}]", "[1e308, 1e308, 1e308]", "[true, 0, 0]"):
        bad = text.replace("direction = [1.0, 0.0, 0.0]", f"direction = {value}", 1)
        with pytest.raises(DataFileError, match="direction must be three finite numbers"):
            load_actuators.__wrapped__(str(_write(tmp_path, "act.toml", bad.encode())))
