"""Calibration of the generic face to FDP sets: the accuracy, plausibility and
rigidity targets, and the math it rests on."""

from __future__ import annotations

import numpy as np
import pytest

from studio.calibration.calibrate import CALIBRATION_FDP_TOLERANCE_MM, Calibrator
from studio.calibration.clearance import CLEARANCE_SPREAD
from studio.calibration.rbf import cardinal_matrix
from studio.calibration.rigid import RIGID_EDGE_TOLERANCE, kabsch
from studio.calibration.untangle import flipped_triangles
from studio.base.errors import StudioError
from studio.population.database import identity_heads


@pytest.fixture(scope="module")
def calibrated(calibrator, random_sets):
    return [calibrator.calibrate(x) for x in random_sets]


@pytest.mark.slow
def test_random_fdp_sets_are_met(calibrated):
    worst = max(r.max_error_mm for r in calibrated)
    assert len(calibrated) == 100 and worst < CALIBRATION_FDP_TOLERANCE_MM


@pytest.mark.slow
def test_no_flipped_triangles(calibrated, mesh):
    for r in calibrated:
        assert r.folds_left == 0
        assert len(flipped_triangles(r.vertices, mesh.vertices, mesh.triangles)) == 0


def _rigid_edges(mesh, parts):
    tris = mesh.triangles
    edges = np.unique(np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1), axis=0)
    out = []
    for part in parts:
        inside = np.isin(edges, part.vertices).all(axis=1)
        out.append(edges[inside])
    return out


@pytest.mark.slow
def test_rigid_parts_keep_their_shape(calibrated, mesh, studio):
    for edges in _rigid_edges(mesh, studio.parts):
        rest = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
        for r in calibrated[:25]:
            now = np.linalg.norm(r.vertices[edges[:, 0]] - r.vertices[edges[:, 1]], axis=1)
            assert np.abs(now / rest - 1).max() < RIGID_EDGE_TOLERANCE


@pytest.mark.slow
def test_the_report_says_what_the_rigid_parts_miss(calibrator, fdps):
    """A raw ICT identity's teeth and tongue are not a rigid copy of the generic face's
    (they scale with the head): the report gives their error apart from the skin's."""
    rng = np.random.default_rng(5)
    n = len(calibrator.fitter.fit(fdps.positions(calibrator.mesh.vertices), "model").coefficients)
    target = fdps.positions(calibrator.mesh.identity_vertices(rng.normal(0.0, 1.0, n)))
    result = calibrator.calibrate(target)
    report = calibrator.error_report(result)
    by_name = {p.name: p for p in report.parts}
    assert set(by_name) == {"eyeball_left", "eyeball_right", "mouth"}
    assert by_name["mouth"].points == ("6.1", "6.2", "6.3", "6.4", "9.8", "9.9", "9.10", "9.11")
    mouth = result.fdp_error_mm[[fdps.index(i) for i in by_name["mouth"].points]]
    assert by_name["mouth"].max_mm == pytest.approx(mouth.max()) and by_name["mouth"].median_mm > 0.2
    assert report.skin_max_mm < CALIBRATION_FDP_TOLERANCE_MM  # the skin is met; the miss is the rigid mouth's
    assert result.max_error_mm == pytest.approx(max(report.skin_max_mm, *(p.max_mm for p in report.parts)))


def test_stage_a_reproduces_database_faces(calibrator, database):
    heads = identity_heads(database.coefficients[:20])
    face = slice(*calibrator.mesh.groups["face"])
    errors = [np.linalg.norm(calibrator.calibrate(database.fdps[k], stages="a").vertices[face] - heads[k][face],
                             axis=1).mean() for k in range(20)]
    assert np.mean(errors) < 0.5 and np.max(errors) < 0.5


def test_generic_points_give_the_generic_face(calibrator, generic_points, mesh):
    r = calibrator.calibrate(generic_points)
    np.testing.assert_allclose(r.coefficients, 0, atol=1e-9)
    np.testing.assert_allclose(r.vertices, mesh.vertices, atol=1e-6)


def test_rbf_is_exact_at_its_control_points(rng):
    centres = rng.uniform(-80, 80, size=(30, 3))
    w = cardinal_matrix(centres, centres, shape_mm=15.0)
    np.testing.assert_allclose(w, np.eye(30), atol=1e-8)
    values = rng.normal(size=(30, 3))
    np.testing.assert_allclose(w @ values, values, atol=1e-8)


def test_rbf_reproduces_linear_fields(rng):
    centres = rng.uniform(-80, 80, size=(25, 3))
    points = rng.uniform(-80, 80, size=(200, 3))
    a, b = rng.normal(size=(3, 3)), rng.normal(size=3)
    w = cardinal_matrix(centres, points, shape_mm=120.0)
    np.testing.assert_allclose(w @ (centres @ a.T + b), points @ a.T + b, atol=1e-6)


def test_rbf_stage_meets_points_outside_the_model(calibrator, generic_points, fdps, mesh, rng, monkeypatch):
    # an FDP set no identity can reproduce: a 6 mm longer nose tip and random skin jitter
    target = generic_points.copy()
    target[fdps.index("9.3")] += [0, -2, 6]
    skin = [k for k, p in enumerate(fdps.parts) if p == "skin" and fdps.rbf[k] and fdps.ids[k] != "11.5"]
    target[skin] += rng.normal(scale=0.5, size=(len(skin), 3))
    target[fdps.index("11.5")] = target[fdps.index("11.4")]
    # 7.1 is defined as the mean of 10.3, 10.4, 2.13, 2.14: keep the set consistent
    target[fdps.index("7.1")] = target[[fdps.index(i) for i in ("10.3", "10.4", "2.13", "2.14")]].mean(axis=0)
    a = calibrator.calibrate(target, stages="a")
    assert a.max_error_mm > 1.0  # stage (a) alone cannot: the RBF does it
    # this jitter turns the left eyeball (its turn about the pupil follows the RBF) 2 mm into the outer
    # eye corner, where the clearance step then pushes the skin and the corner points give way; the RBF
    # stage itself meets every point
    r = calibrator.calibrate(target)
    assert r.penetration_mm == 0.0 and r.folds_left == 0
    eye = np.linalg.norm(generic_points - generic_points[fdps.index("3.5")], axis=1) < 20.0
    assert r.fdp_error_mm[~eye].max() < CALIBRATION_FDP_TOLERANCE_MM and r.max_error_mm < 2.0
    monkeypatch.setitem(calibrator.__dict__, "clearance", NoClearance(calibrator.clearance))
    bare = calibrator.calibrate(target)
    assert bare.max_error_mm < CALIBRATION_FDP_TOLERANCE_MM
    assert bare.penetration_mm > 0.5


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_rigid_invariance(calibrator, random_sets, rng):
    x = random_sets[0]
    rot, shift = _rotation(rng), rng.uniform(-200, 200, size=3)
    base = calibrator.calibrate(x, pose="rigid")
    moved = calibrator.calibrate(x @ rot.T + shift, pose="rigid")
    np.testing.assert_allclose(moved.vertices, base.vertices @ rot.T + shift, atol=1e-4)  # float32 RBF
    assert moved.max_error_mm < CALIBRATION_FDP_TOLERANCE_MM


def test_kabsch_recovers_a_motion(rng):
    p = rng.normal(size=(20, 3))
    rot, shift = _rotation(rng), rng.normal(size=3)
    r, t = kabsch(p, p @ rot.T + shift)
    np.testing.assert_allclose(r, rot, atol=1e-10)
    np.testing.assert_allclose(t, shift, atol=1e-10)
    assert np.linalg.det(r) == pytest.approx(1.0)


@pytest.mark.parametrize("make, message", [
    (lambda p: p[:80], "shape"),
    (lambda p: np.where(np.arange(84)[:, None] == 7, np.nan, p), "NaN or infinite"),
    (lambda p: p + np.inf, "NaN or infinite"),
    (lambda p: p / 1000.0, "span"),
    (lambda p: p.astype(object).tolist() + [["a", "b", "c"]], "shape|numbers"),
])
def test_bad_fdp_sets(calibrator, generic_points, make, message):
    with pytest.raises(StudioError, match=message):
        calibrator.calibrate(make(generic_points))


def test_bad_options(calibrator, generic_points):
    with pytest.raises(StudioError, match="stages"):
        calibrator.calibrate(generic_points, stages="b")
    with pytest.raises(StudioError, match="pose"):
        calibrator.calibrate(generic_points, pose="free")


def test_calibrator_is_reusable(mesh, fdps, random_sets):
    a = Calibrator(mesh, fdps).calibrate(random_sets[1])
    b = Calibrator(mesh, fdps).calibrate(random_sets[1])
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_every_database_face_calibrates_without_folds(studio):
    """A few extreme database faces fold where unfolding cannot help; the
    calibration then gives way to the generic face around the folds."""
    db = studio.database
    for i in (28, 51, 82):  # the ones that folded before that fallback
        cal = studio.calibrator.calibrate(db.fdps[i])
        assert cal.folds_left == 0
        assert np.median(cal.fdp_error_mm) < 0.1 and cal.fdp_error_mm.max() < 5.0


class NoClearance:
    """A calibrator's clearance step switched off (its measure still works):
    ``monkeypatch.setitem(calibrator.__dict__, "clearance", NoClearance(calibrator.clearance))``."""

    def __init__(self, real):
        self.real = real

    def __call__(self, vertices):
        return vertices, self.real.measure(vertices).max_depth_mm

    def measure(self, vertices):
        return self.real.measure(vertices)


@pytest.mark.slow
def test_ordinary_faces_are_untouched_by_the_clearance_step(calibrator, random_sets, database, monkeypatch):
    """Ordinary faces keep their skin over the eyeballs and teeth: the step
    finds nothing to do and hands the very same array back."""
    real = calibrator.clearance
    changed = []

    class Spy(NoClearance):
        def __call__(self, vertices):
            out, depth = real(vertices)
            changed.append(out is not vertices)
            return out, depth

    monkeypatch.setitem(calibrator.__dict__, "clearance", Spy(real))
    for x in np.concatenate([random_sets, database.fdps[:100]]):
        r = calibrator.calibrate(x)
        assert r.penetration_mm == 0.0
    assert len(changed) >= 200 and not any(changed)


def test_clearance_measures_and_removes_skin_inside_a_part(calibrator, mesh):
    """An eyeball pushed 6 mm forward into its lids: the measure sees it (and
    only there), the step pushes the skin out without folds, the eyeball stays
    where it was put and the rest of the head does not move."""
    clr = calibrator.clearance
    g = mesh.vertices
    assert clr.measure(g).max_depth_mm == 0.0 and clr(g)[0] is g
    eye = next(p for p in calibrator.parts if p.name == "eyeball_left")
    v = g.copy()
    v[eye.vertices] += [0.0, 0.0, 6.0]
    before = clr.measure(v)
    assert before["eyeball_left"] > 2.0 and before.count[0] > 50
    assert before["eyeball_right"] == 0.0 and before["mouth"] == 0.0
    out, left = clr(v)
    assert left == 0.0 and clr.measure(out).max_depth_mm == 0.0
    np.testing.assert_array_equal(out[eye.vertices], v[eye.vertices])
    far = np.linalg.norm(g - g[eye.vertices].mean(axis=0), axis=1) > 60.0
    np.testing.assert_array_equal(out[far], v[far])
    assert len(flipped_triangles(out, g, calibrator.untangler.triangles)) == 0
    moved = np.linalg.norm(out - v, axis=1)
    assert 2.0 < moved.max() < 10.0


def test_clearance_field_meets_its_push_with_a_bounded_slope(calibrator, mesh):
    """One deep push: the field is the push itself at the seed, falls off
    with a slope below 0.61 / CLEARANCE_SPREAD along every mesh edge, and
    stops 3 radii away."""
    g = mesh.vertices
    seed = 3000
    push = np.array([[0.0, -3.0, 9.0]])
    reach, move = calibrator.clearance.field(np.array([seed]), push)
    np.testing.assert_allclose(move[np.searchsorted(reach, seed)], push[0], atol=1e-9)
    size = np.zeros(len(g))
    size[reach] = np.linalg.norm(move, axis=1)
    tris = mesh.triangles
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    slope = np.abs(size[edges[:, 0]] - size[edges[:, 1]]) / np.linalg.norm(g[edges[:, 0]] - g[edges[:, 1]], axis=1)
    assert slope.max() <= 0.61 / CLEARANCE_SPREAD
    radius = CLEARANCE_SPREAD * np.linalg.norm(push)
    assert np.linalg.norm(g[reach] - g[seed], axis=1).max() <= 3.0 * radius


def test_calibration_keeps_skin_over_eyeballs_set_forward(calibrator, generic_points, fdps):
    """Any FDP set, not only caricatures: pupils 3 mm ahead of the generic
    lids put the eyeballs into them; the lids give way, the pupils stay."""
    target = generic_points.copy()
    pupils = [fdps.index("3.5"), fdps.index("3.6")]
    target[pupils] += [0.0, 0.0, 3.0]
    r = calibrator.calibrate(target)
    assert r.penetration_mm == 0.0 and r.folds_left == 0
    assert calibrator.clearance.measure(r.vertices).max_depth_mm == 0.0
    assert r.fdp_error_mm[pupils].max() < CALIBRATION_FDP_TOLERANCE_MM
