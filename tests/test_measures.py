"""The formula language and the identikit measures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from studio.base.errors import DataFileError
from studio.population.formula import parse_formula
from studio.population.measures import load_measures
from studio.base.paths import rules_dir

GOLDEN = Path(__file__).parent / "golden"


def _parse(fdps, text):
    return parse_formula(text, fdps.index, "test")


def test_formula_functions(fdps, generic_points):
    p = lambda i: generic_points[fdps.index(i)]  # noqa: E731
    assert _parse(fdps, "dist('8.3', '8.4')").evaluate(generic_points) == pytest.approx(np.linalg.norm(p("8.3") - p("8.4")))
    assert _parse(fdps, "dx('8.3', '8.4')").evaluate(generic_points) == pytest.approx(p("8.3")[0] - p("8.4")[0])
    assert _parse(fdps, "dy('lip_corner_left', 'chin_bottom')").evaluate(generic_points) == pytest.approx(
        p("8.3")[1] - p("2.1")[1])
    mid = _parse(fdps, "dist(mid('3.5', '3.6'), '9.3')").evaluate(generic_points)
    assert mid == pytest.approx(np.linalg.norm((p("3.5") + p("3.6")) / 2 - p("9.3")))
    f = _parse(fdps, "mean(dist('3.7', '3.11'), 2 * 3) - -1 + abs(-2) / 2")
    assert f.evaluate(generic_points) == pytest.approx((np.linalg.norm(p("3.7") - p("3.11")) + 6) / 2 + 1 + 1)
    assert set(f.points_used) == {"3.7", "3.11"}


def test_formula_is_vectorised(fdps, database):
    f = _parse(fdps, "dist('8.3', '8.4')")
    out = f.evaluate(database.fdps[:7])
    assert out.shape == (7,)
    np.testing.assert_allclose(out, [f.evaluate(x) for x in database.fdps[:7]])


@pytest.mark.parametrize("text, message", [
    ("", "empty formula"),
    ("dist('8.3',", "cannot parse"),
    ("dist('8.3', '99.9')", "unknown feature point"),
    ("__import__('os').system('true')", "unsupported"),
    ("dist(8.3, 8.4)", "expected a feature point"),
    ("dist('8.3')", "takes two points"),
    ("'8.3' + 1", "unsupported"),
    ("x", "unknown name 'x'"),
])
def test_formula_errors(fdps, text, message):
    with pytest.raises(DataFileError, match=message):
        _parse(fdps, text)


def test_at_least_twelve_measures_each_defined_once():
    measures = load_measures()
    required = {"face_length", "face_width", "forehead_height", "eye_separation", "eye_width", "nose_length",
                "nose_width", "nose_protrusion", "mouth_width", "lip_thickness", "chin_length", "jaw_width"}
    assert required <= set(measures.names) and len(measures) >= 12
    assert len(set(measures.names)) == len(measures)


def test_generic_measures_match_golden(generic_points):
    golden = json.loads((GOLDEN / "generic_measures.json").read_text())
    values = dict(zip(load_measures().names, load_measures().evaluate(generic_points)))
    assert set(values) == set(golden["measures"])
    for name, value in golden["measures"].items():
        assert abs(values[name] - value) <= golden["tolerance"], name


def _rotation(angles):
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


@settings(max_examples=25, deadline=None)
@given(st.tuples(*[st.floats(-np.pi, np.pi)] * 3), st.tuples(*[st.floats(-500, 500)] * 3))
def test_measures_do_not_change_when_the_head_moves(generic_points, angles, shift):
    moved = generic_points @ _rotation(angles).T + np.array(shift)
    ms = load_measures()
    mm = [k for k, m in enumerate(ms.measures) if m.unit == "mm"]
    np.testing.assert_allclose(ms.evaluate(moved)[mm], ms.evaluate(generic_points)[mm], atol=1e-6)


def test_measures_file_rejects_unknown_version(tmp_path):
    text = (rules_dir() / "measures.toml").read_text().replace("format_version = 1", "format_version = 7")
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(DataFileError, match="unknown format_version 7"):
        load_measures(str(tmp_path / "m.toml"))


def test_measures_file_rejects_duplicates_and_bad_units(tmp_path):
    base = (rules_dir() / "measures.toml").read_text()
    (tmp_path / "a.toml").write_text(base.replace('name = "jaw_width"', 'name = "chin_width"'))
    with pytest.raises(DataFileError, match="defined twice"):
        load_measures(str(tmp_path / "a.toml"))
    (tmp_path / "b.toml").write_text(base.replace('unit = "mm"', 'unit = "inch"', 1))
    with pytest.raises(DataFileError, match="unit must be"):
        load_measures(str(tmp_path / "b.toml"))
