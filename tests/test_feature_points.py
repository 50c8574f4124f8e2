"""The MPEG-4 feature-point annotation and the FAPUs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studio.base.constants import FDP_GROUP_SIZES
from studio.base.errors import DataFileError, StudioError
from studio.generic.fapu import compute_fapu
from studio.generic.feature_points import load_feature_points, standard_fdp_ids
from studio.base.paths import generic_face_dir

GOLDEN = Path(__file__).parent / "golden"


def test_all_84_standard_points_in_order(fdps):
    assert len(fdps) == 84 == sum(FDP_GROUP_SIZES.values())
    assert fdps.ids == standard_fdp_ids()
    assert fdps.ids[0] == "2.1" and fdps.ids[-1] == "11.6"
    assert len(set(fdps.names)) == 84


def test_rows_are_affine_combinations(fdps):
    sums = np.asarray(fdps.selector.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums, 1.0)


def test_mean_face_points_are_mirror_symmetric(generic_points, fdps):
    left, right = np.array(fdps.mirror_pairs).T
    assert len(left) == 32
    mirrored = generic_points[left] * [-1, 1, 1]
    np.testing.assert_allclose(mirrored, generic_points[right], atol=0.1)
    np.testing.assert_allclose(generic_points[fdps.midline, 0], 0.0, atol=0.1)


def test_left_is_the_subjects_left(generic_points, fdps):
    for left, right in fdps.mirror_pairs:
        assert generic_points[left, 0] > generic_points[right, 0]


def test_reused_landmarks_are_the_shipped_vertices(fdps, mesh):
    assert len(fdps.landmark68) == 27  # every coincident landmark is reused
    for pid, lmk in fdps.landmark68.items():
        row = fdps.selector[fdps.index(pid)]
        assert row.nnz == 1 and row.indices[0] == mesh.landmarks68[lmk]


def test_rigid_points_sit_on_their_parts(studio, fdps):
    for part in studio.parts:
        for row in part.fdp_rows:
            assert np.isin(fdps.selector[row].indices, part.vertices).all()
    assert fdps.parts[fdps.index("3.5")] == "eyeball_left"
    assert fdps.parts[fdps.index("9.10")] == "mouth"
    assert fdps.parts[fdps.index("6.1")] == "mouth"


def test_points_are_where_the_standard_puts_them(generic_points, fdps):
    p = {pid: generic_points[fdps.index(pid)] for pid in fdps.ids}
    skin = [k for k, part in enumerate(fdps.parts) if part == "skin"]
    assert p["9.3"][2] == generic_points[skin, 2].max()  # nose tip: most anterior
    assert p["11.4"][1] == generic_points[:, 1].max()  # top of skull: highest
    assert p["11.6"][2] == generic_points[:, 2].min()  # back of skull: rearmost
    assert p["2.1"][1] < p["2.10"][1] < p["8.2"][1] < p["8.1"][1] < p["9.15"][1] < p["9.3"][1]
    assert p["3.3"][1] < p["3.5"][1] < p["3.1"][1] < p["3.13"][1] < p["4.3"][1]
    assert p["3.11"][0] < p["3.5"][0] < p["3.7"][0]  # inner corner, pupil, outer corner
    assert p["8.4"][0] < p["2.5"][0] < 0 < p["2.4"][0] < p["8.3"][0]
    assert p["9.10"][1] < p["9.8"][1] and p["9.9"][1] < p["9.11"][1]  # teeth
    assert p["6.1"][2] > p["6.2"][2]  # tongue tip in front of its body
    assert p["10.5"][1] < p["10.3"][1] < p["10.1"][1] and p["10.3"][2] < p["10.1"][2]
    np.testing.assert_allclose(p["11.5"], p["11.4"])  # bald generic head


def test_fapu_of_the_generic_face_matches_golden(generic_points):
    golden = json.loads((GOLDEN / "generic_fapu.json").read_text())
    fapu = compute_fapu(generic_points).to_dict()
    for name, value in golden["fapu"].items():
        assert abs(fapu[name] - value) <= golden["tolerance_mm"], name


def test_fapu_definitions(generic_points, fdps):
    f = compute_fapu(generic_points)
    p = lambda i: generic_points[fdps.index(i)]  # noqa: E731
    assert f.ES0 == pytest.approx(p("3.5")[0] - p("3.6")[0])
    assert f.IRISD0 == pytest.approx(p("3.1")[1] - p("3.3")[1])
    assert f.ENS0 == pytest.approx(p("3.5")[1] - p("9.15")[1])
    assert f.MNS0 == pytest.approx(p("9.15")[1] - p("2.2")[1])
    assert f.MW0 == pytest.approx(p("8.3")[0] - p("8.4")[0])
    assert f.units["ES"] == pytest.approx(f.ES0 / 1024) and f.units["AU"] == 1e-5


def test_fapu_rejects_an_upside_down_face(generic_points):
    with pytest.raises(StudioError, match="not positive"):
        compute_fapu(generic_points * [1, -1, 1])


def _variant(tmp_path, edit) -> str:
    text = (generic_face_dir() / "feature_points.toml").read_text()
    path = tmp_path / "fp.toml"
    path.write_text(edit(text))
    return str(path)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("format_version = 1", "format_version = 2"), "unknown format_version"),
    (lambda t: t.replace("format_version = 1", ""), "missing format_version"),
    (lambda t: t.replace('id = "11.6"', 'id = "11.7"'), "not an MPEG-4 feature point"),
    (lambda t: t.replace('id = "11.6"', 'id = "11.5"'), "defined twice"),
    (lambda t: t.replace("vertex = 966 ", "vertex = 99999 "), "out of range"),
    (lambda t: t.replace("weights = [0.5, 0.5]", "weights = [0.5, 0.6]", 1), "weights sum"),
    (lambda t: t.replace('quality = "high"', 'quality = "best"', 1), "quality must be"),
    (lambda t: t + "\n[[point\n", "invalid TOML"),
])
def test_loader_rejects_broken_files(tmp_path, edit, message):
    with pytest.raises(DataFileError, match=message):
        load_feature_points(_variant(tmp_path, edit))
