"""The FDP calibration file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studio.base.errors import DataFileError, StudioError
from studio.formats.fdp_file import FORMAT, read_fdp_file, write_fdp_file


def test_round_trip_is_exact_to_the_stored_precision(tmp_path, random_sets, fdps):
    path = write_fdp_file(tmp_path / "a.fdp.json", random_sets[0], {"name": "test"}, {"mouth_width": 50.123456})
    doc = read_fdp_file(path)
    np.testing.assert_allclose(doc.points, random_sets[0], atol=5e-5)
    assert doc.generator == {"name": "test"} and doc.measures == {"mouth_width": 50.1235}
    raw = json.loads(path.read_text())
    assert raw["format"] == FORMAT and raw["format_version"] == 1 and raw["units"] == "mm"
    assert list(raw["feature_points"]) == list(fdps.ids)
    assert set(raw["fapu"]) == {"IRISD0", "ES0", "ENS0", "MNS0", "MW0", "units"}
    assert raw["fapu"]["units"]["AU"] == 1e-5


def test_same_set_gives_identical_bytes(tmp_path, random_sets):
    a = write_fdp_file(tmp_path / "a.json", random_sets[2]).read_bytes()
    b = write_fdp_file(tmp_path / "b.json", random_sets[2].copy()).read_bytes()
    assert a == b


def _good(tmp_path, random_sets):
    return json.loads(write_fdp_file(tmp_path / "g.json", random_sets[0]).read_text())


def _case(tmp_path, text: str | bytes):
    path = tmp_path / "case.fdp.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format_version=2), "unknown format_version 2"),
    (lambda d: d.update(format="other"), "'format' must be"),
    (lambda d: d["feature_points"].pop("8.3"), "missing feature point\\(s\\) 8.3"),
    (lambda d: d["feature_points"].update({"12.1": [0, 0, 0]}), "unknown feature point id\\(s\\) 12.1"),
    (lambda d: d["feature_points"].update({"2.1": [0, 0]}), "2.1 must be \\[x, y, z\\]"),
    (lambda d: d["feature_points"].update({"2.1": ["a", 0, 0]}), "2.1 must be"),
    (lambda d: d["feature_points"].update({"2.1": [True, 0, 0]}), "2.1 must be"),
    (lambda d: d.update(feature_points=[1, 2, 3]), "'feature_points' must be an object"),
    (lambda d: d.update(units="cm"), "units must be 'mm'"),
])
def test_rejects_bad_content(tmp_path, random_sets, mutate, message):
    doc = _good(tmp_path, random_sets)
    mutate(doc)
    with pytest.raises(DataFileError, match=message):
        read_fdp_file(_case(tmp_path, json.dumps(doc)))


def test_rejects_nan_and_infinity(tmp_path, random_sets):
    text = json.dumps(_good(tmp_path, random_sets))
    first = text.index("[", text.index('"2.1"')) + 1
    for bad in ("NaN", "Infinity", "-Infinity"):
        with pytest.raises(DataFileError, match="non-finite|NaN or infinite"):
            read_fdp_file(_case(tmp_path, text[:first] + bad + text[text.index(",", first):]))


def test_rejects_truncated_malformed_and_binary_files(tmp_path, random_sets):
    text = json.dumps(_good(tmp_path, random_sets))
    with pytest.raises(DataFileError, match="malformed or truncated JSON"):
        read_fdp_file(_case(tmp_path, text[: len(text) // 2]))
    with pytest.raises(DataFileError, match="empty file"):
        read_fdp_file(_case(tmp_path, ""))
    with pytest.raises(DataFileError, match="not UTF-8"):
        read_fdp_file(_case(tmp_path, b"\xff\xfe\x00garbage"))
    with pytest.raises(DataFileError, match="not a JSON object"):
        read_fdp_file(_case(tmp_path, "[1, 2, 3]"))
    with pytest.raises(DataFileError, match="too large"):
        read_fdp_file(_case(tmp_path, " " * (2 << 20)))
    with pytest.raises(DataFileError, match="not found"):
        read_fdp_file(tmp_path / "nope.json")
    with pytest.raises(DataFileError, match="is a folder"):
        read_fdp_file(tmp_path)


def test_rejects_a_face_that_is_not_neutral_upright(tmp_path, random_sets):
    with pytest.raises(StudioError, match="not positive"):
        write_fdp_file(tmp_path / "x.json", random_sets[0] * [1, -1, 1])
    assert not list(tmp_path.iterdir())  # nothing half-written
