"""Facial proportions and caricatures (issue 6, the arithmetic and the command)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from studio.calibration.rigid import RIGID_EDGE_TOLERANCE, kabsch
from studio.cli import main
from studio.base.errors import DataFileError, StudioError
from studio.generators.caricature import caricature, check_factor, exaggerate_difference, proportion_targets
from studio.population.measures import load_measures
from studio.population.proportions import MIN_PROPORTIONS, load_proportions, parse_proportions
from studio.formats.face_files import write_face_files


@pytest.fixture(scope="module")
def stats(studio):
    return studio.proportion_stats


@pytest.fixture(scope="module")
def modes(studio):
    return studio.model.components * studio.model.sigma[:, None]


def test_proportions_are_data_with_enough_entries(stats):
    p = load_proportions()
    assert len(p) >= MIN_PROPORTIONS and len(set(p.names)) == len(p)
    z = stats.z(stats_population_fdps(stats))
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=1e-9)


def stats_population_fdps(stats):
    from studio.population.database import default_database

    return default_database().fdps


def test_proportions_file_is_checked():
    m = load_measures()
    ok = {"format_version": 1, "proportion": [{"name": f"p{k}", "formula": "nose_length / face_length"}
                                              for k in range(MIN_PROPORTIONS)]}
    assert len(parse_proportions(ok, m)) == MIN_PROPORTIONS
    for doc, message in [({"proportion": []}, "no \\[\\[proportion\\]\\]"),
                         ({"proportion": ok["proportion"][:3]}, "at least 15"),
                         ({"proportion": [{"name": "x", "formula": "nose_length / nope"}] * 15}, "nope"),
                         ({"proportion": [{"name": "face_length", "formula": "nose_length"}]}, "new snake_case")]:
        with pytest.raises(DataFileError, match=message):
            parse_proportions(doc, m)


def test_proportions_are_invariant_to_pose_and_scale(studio, stats, rng):
    x = studio.database.fdps[5]
    a = np.radians(rng.uniform(-40, 40, 3))
    from scipy.spatial.transform import Rotation

    moved = 1.3 * x @ Rotation.from_rotvec(a).as_matrix().T + rng.normal(0, 50, 3)
    np.testing.assert_allclose(stats.proportions.evaluate(moved), stats.proportions.evaluate(x), rtol=1e-9)


def test_difference_caricature_properties(studio, stats, rng):
    mean = studio.model.mean
    x = studio.database.fdps[7]
    np.testing.assert_allclose(caricature(x, mean, stats, 1.0).points, x, atol=1e-9)  # factor 1: the face
    zero = caricature(x, mean, stats, 0.0).points  # factor 0: the mean face, in the face's pose
    rot, trans = kabsch(mean, zero)
    np.testing.assert_allclose(mean @ rot.T + trans, zero, atol=1e-6)
    # Mahalanobis distance grows with the factor, exactly
    m1 = studio.model.mahalanobis(x, align=True)
    for f in (0.5, 1.5, 2.5):
        got = studio.model.mahalanobis(caricature(x, mean, stats, f).points, align=True)
        assert got == pytest.approx(f * m1, rel=1e-6)
    # a rigid motion of the face moves its caricature the same way
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix()
    t = rng.normal(0, 20, 3)
    np.testing.assert_allclose(exaggerate_difference(x @ r.T + t, mean, 1.7),
                               exaggerate_difference(x, mean, 1.7) @ r.T + t, atol=1e-6)


def test_distinctiveness_rises_with_the_factor(studio, stats, modes):
    mean = studio.model.mean
    for i in range(5):
        x = studio.database.fdps[i]
        for kw in ({}, {"top": 5}):
            d = [caricature(x, mean, stats, f, modes=modes, **kw).distinctiveness for f in (0.5, 1.0, 1.5, 2.0)]
            assert np.all(np.diff(d) > 0), (i, kw, d)


def test_top_proportions_reach_their_targets(studio, stats, modes):
    x = studio.database.fdps[11]
    c = caricature(x, studio.model.mean, stats, 1.8, top=4, modes=modes)
    assert c.mode == "proportions" and len(c.selected) == 4
    order = np.argsort(-np.abs(c.z_before))[:4]
    assert set(c.selected) == {stats.proportions.names[k] for k in order}
    # each goes most of the way (the change is regularised: a least-Mahalanobis compromise)
    wanted, got = 0.8 * c.z_before[order], c.z_after[order] - c.z_before[order]
    assert np.all(got * wanted > 0) and np.all(np.abs(got) >= 0.85 * np.abs(wanted)), (got, wanted)
    others = np.setdiff1d(np.arange(len(c.z_before)), order)
    shift = np.abs(c.z_after[others] - c.z_before[others])
    # the rest keep theirs, roughly (proportions sharing a measure move together)
    assert shift.max() < 1.0 and shift.mean() < 0.35
    # named proportions
    c2 = caricature(x, studio.model.mean, stats, 2.0, names=("nose_width_to_face_width",), modes=modes)
    k = stats.proportions.index("nose_width_to_face_width")
    assert abs(c2.z_after[k] - c2.z_before[k]) >= 0.7 * abs(c2.z_before[k])


def test_weighted_targets():
    z = np.array([2.0, -1.0, 0.5])
    t, sel = proportion_targets(z, 1.5)
    np.testing.assert_allclose(t, z * (1 + 0.5 * np.abs(z) / 2.0))
    assert sel.all()
    t, sel = proportion_targets(z, 3.0, top=1)
    np.testing.assert_allclose(t, [6.0, -1.0, 0.5])


@pytest.mark.parametrize("factor, message", [(float("nan"), "finite"), (-0.5, "between 0"), (1e9, "between 0"),
                                             ("abc", "a number"), (None, "a number")])
def test_bad_factors(factor, message):
    with pytest.raises(StudioError, match=message):
        check_factor(factor)


def test_bad_caricature_requests(studio, stats, modes):
    x = studio.database.fdps[0]
    mean = studio.model.mean
    with pytest.raises(StudioError, match="unknown proportion 'nose'"):
        caricature(x, mean, stats, 1.5, names=("nose",), modes=modes)
    with pytest.raises(StudioError, match="not both"):
        caricature(x, mean, stats, 1.5, top=2, names=("eye_opening",), modes=modes)
    with pytest.raises(StudioError, match="top must be a whole number from 1 to 20"):
        caricature(x, mean, stats, 1.5, top=0, modes=modes)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(StudioError, match="84 finite"):
        caricature(bad, mean, stats, 1.5)


@pytest.mark.slow
def test_the_achieved_figures_are_measured_on_the_heads(studio):
    fdps, model = studio.feature_points, studio.model
    source = studio.random_faces(1, seed=3, sigma=2.0)[0]
    made, c = studio.caricature(source, 1.5)
    a = studio.caricature_achieved(source, made, c.factor)
    on_source, on_made = fdps.positions(source.vertices), fdps.positions(made.vertices)
    assert a.mahalanobis_source == pytest.approx(model.mahalanobis(on_source), rel=1e-9)
    assert a.mahalanobis_made == pytest.approx(model.mahalanobis(on_made), rel=1e-9)
    # the skin grows by the factor, the rigid pupils, teeth and tongue less: the whole a little less
    assert 1.3 < a.growth < 1.5 and a.factor == 1.5
    errors = np.linalg.norm(on_made - made.fdps, axis=1)
    assert a.max_error_mm == pytest.approx(errors.max(), abs=1e-6)
    assert a.median_error_mm == pytest.approx(np.median(errors), abs=1e-6) and a.median_error_mm < 0.01
    assert a.worst_point == fdps.ids[int(np.argmax(errors))]


@pytest.fixture(scope="module")
def face_file(studio, tmp_path_factory):
    folder = tmp_path_factory.mktemp("car")
    face = studio.random_faces(1, seed=3, sigma=2.0)[0]
    return folder / write_face_files(face, folder, ("fdp",))[0]


@pytest.mark.slow
@pytest.mark.render
def test_caricature_command(capsys, face_file, tmp_path):
    code = main(["caricature", str(face_file), "--factor", "1.5", "--out", str(tmp_path / "c"), "--formats", "fdp,glb"])
    out = capsys.readouterr().out
    assert code == 0 and "difference caricature x1.5" in out and "0 flipped triangles" in out
    # what the calibrated heads show, not what was asked
    growth = float(re.search(r"on the calibrated heads Mahalanobis [0-9.]+ -> [0-9.]+ \(x([0-9.]+);", out).group(1))
    assert 1.2 < growth < 1.5
    assert re.search(r"feature points [0-9.]+ mm \(median\) and [0-9.]+ mm \(max, [0-9.]+\) from the "
                     r"caricature's FDP file", out)
    doc = json.loads(next((tmp_path / "c").glob("*.fdp.json")).read_text())
    g = doc["generator"]
    assert g["name"] == "caricature" and g["factor"] == 1.5 and len(g["proportions_z"]) == 20
    assert (tmp_path / "c" / "face_0000_caricature.glb").exists()
    code = main(["caricature", str(face_file), "--list"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0 and len(lines) == 20 and " SD " in lines[0]


# the cases marked slow fail only after the face is loaded and the model is fitted
@pytest.mark.parametrize("args, message", [
    pytest.param(["--factor", "nan"], "finite", marks=pytest.mark.slow),
    pytest.param(["--factor", "-1"], "between 0", marks=pytest.mark.slow),
    pytest.param(["--factor", "99"], "between 0", marks=pytest.mark.slow),
    (["--factor", "x"], "not a number"),
    pytest.param(["--factor", "2", "--top", "0"], "from 1 to 20", marks=pytest.mark.slow),
    pytest.param(["--factor", "2", "--proportions", "nose"], "unknown proportion", marks=pytest.mark.slow),
    ([], "--factor and --out"),
    (["--factor", "2", "--name", "../x"], "file name")])
def test_caricature_command_bad_input(capsys, face_file, tmp_path, args, message):
    code = main(["caricature", str(face_file), "--out", str(tmp_path / "bad"), *args] if args else
                ["caricature", str(face_file)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
@pytest.mark.render
def test_strong_caricatures_do_not_fold(studio):
    """At factor 2 the exaggerated lids and lips would fold the skin; the
    calibration gives way to the source face around those folds."""
    for seed in (3, 4):
        face = studio.random_faces(1, seed=seed, sigma=3.0)[0]
        made, _ = studio.caricature(face, 2.0)
        cal = made.calibration
        assert cal.folds_left == 0
        if seed == 3:  # this one would fold: some feature points gave way (so the fallback ran)
            assert cal.fdp_error_mm.max() > 0.2
        assert np.median(cal.fdp_error_mm) < 0.5  # most feature points are where the caricature put them


def test_relax_towards_unfolds_and_stops(studio):
    from studio.calibration.untangle import flipped_triangles, relax_towards

    u = studio.calibrator.untangler
    g = studio.mesh.vertices
    bent = g.copy()
    t = u.triangles[5000]
    bent[t[0]] = g[t[1]] + 2.0 * (g[t[1]] - g[t[0]])  # a vertex pulled across its triangle
    assert len(flipped_triangles(bent.astype(np.float32), None, u.triangles, u.generic_normals)) > 0
    out, left = relax_towards(bent, g, u.triangles, u.generic_normals, g)
    assert left == 0 and len(flipped_triangles(out.astype(np.float32), None, u.triangles, u.generic_normals)) == 0
    far = np.linalg.norm(g - g[t[0]], axis=1) > 40.0
    np.testing.assert_array_equal(out[far], bent[far])  # only near the fold


def test_rigid_parts_move_with_the_skin_around_them(studio, rng):
    from scipy.spatial.transform import Rotation

    from studio.generators.caricature import carry_parts

    x = studio.database.fdps[2]
    parts = tuple((p.fdp_rows, p.follow_rows) for p in studio.parts)
    assert all(len(f) >= 3 for _, f in parts)
    r = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).as_matrix()
    moved = x @ r.T + [3.0, -2.0, 1.0]
    wild = moved + rng.normal(0, 5.0, x.shape)  # the parts' own points thrown about
    follows = np.concatenate([f for _, f in parts])
    wild[follows] = moved[follows]
    got = carry_parts(x, wild, parts)
    for rows, _ in parts:  # the parts come back to the rigid motion of their surroundings
        np.testing.assert_allclose(got[rows], moved[rows], atol=1e-6)
    others = np.setdiff1d(np.arange(84), np.concatenate([rows for rows, _ in parts]))
    np.testing.assert_array_equal(got[others], wild[others])


def _rigid_parts_rigid(studio, vertices):
    tris, g = studio.mesh.triangles, studio.mesh.vertices
    for part in studio.parts:
        t = tris[np.isin(tris, part.vertices).all(axis=1)]
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
        rest = np.linalg.norm(g[e[:, 0]] - g[e[:, 1]], axis=1)
        now = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
        assert np.abs(now / rest - 1).max() < RIGID_EDGE_TOLERANCE, part.name


@pytest.mark.slow
@pytest.mark.parametrize("index", [8, 82])
def test_extreme_caricatures_keep_the_skin_over_eyes_and_teeth(studio, index, monkeypatch):
    """Database faces 8 and 82 at factor 2: the identity fit shrinks their eyes
    and mouth, and the generic eyeballs and teeth, put back rigidly, came
    through the lids, cheeks and upper lip (the sclera white below the eyes,
    gums under the nose). The calibration pushes the skin out, without folds."""
    from test_calibration import NoClearance

    from studio.calibration.untangle import flipped_triangles

    cal = studio.calibrator
    source = studio.face_from_fdps(studio.database.fdps[index])
    made, _ = studio.caricature(source, 2.0)
    r = made.calibration
    assert r.folds_left == 0 and r.penetration_mm == 0.0
    assert cal.clearance.measure(r.vertices).max_depth_mm == 0.0
    assert len(flipped_triangles(r.vertices, studio.mesh.vertices, cal.untangler.triangles)) == 0
    _rigid_parts_rigid(studio, r.vertices)
    # the lids, cheeks and nose give way around the eyeballs and teeth, and the fold fallback blends
    # towards the source (of the 100 benchmark faces these two give way most: median 0.8 and 1.4 mm)
    assert np.median(r.fdp_error_mm) < 2.0
    # what the step prevents: without it the skin lies millimetres inside the parts
    monkeypatch.setitem(cal.__dict__, "clearance", NoClearance(cal.clearance))
    bare = cal.calibrate(made.fdps, fold_reference=source.vertices)
    assert bare.penetration_mm > 3.0
    # and the source face itself, not penetrating, comes out the same either way
    np.testing.assert_array_equal(cal.calibrate(source.fdps).vertices, source.vertices)


def _showing_through(studio, vertices, materials, size=512):
    """Pixels of a front view where one of ``materials`` is seen in front of face
    skin lying behind it (more than 0.3 mm): a rigid part showing through the skin.
    The eyes seen through the open lids have no skin behind them (the skin's
    back faces are not drawn), so they do not count."""
    r = studio.renderer
    seen = r.render(vertices, "front", size, antialias=False).depth
    skin = r.render(vertices, "front", size, only=frozenset({"M_Face"}), antialias=False).depth
    part = r.render(vertices, "front", size, only=frozenset(materials), antialias=False).depth
    front = (part > 0) & (np.abs(part - seen) < 0.05)
    return int((front & (skin > part + 0.3)).sum())


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("index", [8, 82])
def test_extreme_caricatures_show_no_sclera_or_gums_through_the_skin(studio, index, monkeypatch):
    """What one sees: in the front view of database faces 8 and 82 at factor 2,
    no gums or teeth in front of the skin and at most a few eyeball pixels at
    the lids' rims (hundreds to thousands without the clearance step)."""
    from test_calibration import NoClearance

    eyes = ("M_ScleraLeft", "M_IrisLeft", "M_ScleraRight", "M_IrisRight")
    mouth = ("M_GumsTongue", "M_Teeth")
    cal = studio.calibrator
    source = studio.face_from_fdps(studio.database.fdps[index])
    made, _ = studio.caricature(source, 2.0)
    assert _showing_through(studio, made.vertices, mouth) == 0
    assert _showing_through(studio, made.vertices, eyes) < 30
    monkeypatch.setitem(cal.__dict__, "clearance", NoClearance(cal.clearance))
    bare = cal.calibrate(made.fdps, fold_reference=source.vertices).vertices
    assert _showing_through(studio, bare, eyes) + _showing_through(studio, bare, mouth) > 500
