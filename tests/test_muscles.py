"""Muscles, the spring skin and the rig."""

from __future__ import annotations

import numpy as np
import pytest

from studio.animation.muscles import linear_field, load_actuators, load_muscles, parse_muscles, sphincter_field
from studio.animation.rig import FaceRig
from studio.animation.skin import SkinSheet, edges_of
from studio.base.errors import DataFileError, StudioError
from studio.base.datafile import load_versioned_toml
from studio.base.paths import generic_face_dir

REQUIRED = ["zygomatic_major", "zygomatic_minor", "levator_labii_superioris", "levator_labii_alaeque_nasi",
            "depressor_anguli_oris", "depressor_labii_inferioris", "mentalis", "risorius", "buccinator",
            "orbicularis_oris", "frontalis_inner", "frontalis_outer", "corrugator", "procerus", "orbicularis_oculi"]


@pytest.fixture(scope="module")
def rig(mesh):
    return FaceRig(mesh.vertices)


def test_at_least_24_muscles_covering_the_required_ones():
    muscles = load_muscles()
    names = [m.name for m in muscles]
    real = [m for m in muscles if m.type in ("linear", "sphincter")]
    assert len(real) >= 24
    for required in REQUIRED:
        assert any(n.startswith(required) for n in names), required
    assert {m.type for m in muscles} >= {"linear", "sphincter"}
    assert sum(n.startswith("orbicularis_oris") for n in names) >= 1
    for m in muscles:
        assert 0 < m.pull_mm and 0 <= m.stiffness <= 1
    assert len(load_actuators()) >= 8


def test_mirrored_muscles_are_mirror_images(rig):
    names = rig.muscle_names
    for k, name in enumerate(names):
        if name.endswith("_left"):
            j = names.index(name[:-5] + "_right")
            a, b = rig.basis[k].astype(float), rig.basis[j].astype(float)
            # the generic face is symmetric: the right field is the left one mirrored
            assert np.isclose(np.abs(a).sum(), np.abs(b).sum(), rtol=0.05), name
            assert np.isclose(a[:, 0].sum(), -b[:, 0].sum(), rtol=0.1, atol=1.0), name


def test_muscle_file_of_an_unknown_format_version_is_refused(tmp_path):
    text = (generic_face_dir() / "muscles.toml").read_text(encoding="utf-8")
    assert text.count("\nformat_version = 1\n") == 1
    good, bad = tmp_path / "good" / "muscles.toml", tmp_path / "bad" / "muscles.toml"
    for path, body in ((good, text), (bad, text.replace("\nformat_version = 1\n", "\nformat_version = 3\n"))):
        path.parent.mkdir()
        path.write_text(body, encoding="utf-8")
    # the copy loads as the real file does, so only the version can make the other fail
    assert [m.name for m in load_muscles(str(good))] == [m.name for m in load_muscles()]
    with pytest.raises(DataFileError, match=r"muscles\.toml: unknown format_version 3\b"):
        load_muscles(str(bad))


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["muscle"][0].update(type="spiral"), "type must be"),
    (lambda d: d["muscle"][0]["tail"].update(points=["42.1"]), "unknown feature point"),
    (lambda d: d["muscle"][0].update(falloff_end=0.5), "falloff_end must exceed|outside"),
    (lambda d: d["muscle"][0].update(region="middle"), "region must be"),
])
def test_muscle_file_is_validated(fdps, edit, message):
    doc = load_versioned_toml(generic_face_dir() / "muscles.toml")
    edit(doc)
    with pytest.raises(DataFileError, match=message):
        parse_muscles(doc, fdps)


def test_waters_linear_field():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-60, 60, size=(4000, 3))
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    tail, head = np.array([0.0, 0.0, 0.0]), np.array([0.0, 40.0, 0.0])
    d, s = linear_field(pts, normals, tail, head, 30.0, 1.0, 1.4, 10.0, slide=0.0)
    rel = pts - tail
    dist = np.linalg.norm(rel, axis=1)
    angle = np.degrees(np.arccos(np.clip(rel @ [0, 1, 0] / dist, -1, 1)))
    assert np.all(s[(angle > 30) | (dist > 56)] == 0)  # outside the cone or past the falloff end
    moving = s > 0.05
    # every moving point is pulled straight at the tail
    cos = np.einsum("ij,ij->i", d[moving], -rel[moving]) / (np.linalg.norm(d[moving], axis=1) * dist[moving])
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    assert np.linalg.norm(d, axis=1).max() <= 10.0 + 1e-9
    d2, _ = linear_field(pts, normals, tail, head, 30.0, 1.0, 1.4, 20.0, slide=0.0)
    np.testing.assert_allclose(d2, 2 * d)  # linear in the pull


def test_sphincter_pulls_inward_inside_its_ellipse():
    xs, ys = np.meshgrid(np.linspace(-40, 40, 41), np.linspace(-30, 30, 31))
    pts = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    d, s = sphincter_field(pts, normals, np.zeros(3), 30.0, 20.0, 5.0, 4.0)
    rho = np.sqrt((pts[:, 0] / 30) ** 2 + (pts[:, 1] / 20) ** 2)
    assert np.all(np.linalg.norm(d[rho >= 1], axis=1) == 0)
    inside = (rho < 0.95) & (rho > 0.05)
    assert np.all(np.einsum("ij,ij->i", d[inside, :2], pts[inside, :2]) < 0)  # towards the centre
    assert np.all(d[inside, 2] > 0)  # and forward (protrusion)


def test_spring_sheet_is_linear_and_keeps_bone_fixed(mesh, rig, rng):
    sheet = rig.sheet
    a = rng.normal(size=(mesh.n_vertices, 3))
    b = rng.normal(size=(mesh.n_vertices, 3))
    np.testing.assert_allclose(sheet.relax(a + 2 * b), sheet.relax(a) + 2 * sheet.relax(b), atol=1e-9)
    out = sheet.relax(a)
    assert np.all(out[~rig.free] == 0)


def test_spring_sheet_spreads_smoothly():
    # a strip of triangles; displacing the middle spreads to the free neighbours
    n = 40
    top, bottom = np.arange(n), np.arange(n, 2 * n)
    tris = np.concatenate([np.c_[top[:-1], bottom[:-1], top[1:]], np.c_[top[1:], bottom[:-1], bottom[1:]]])
    free = np.ones(2 * n, dtype=bool)
    free[[0, n - 1, n, 2 * n - 1]] = False  # the ends are bone
    strength = np.zeros(2 * n)
    strength[[n // 2, n + n // 2]] = 1.0
    sheet = SkinSheet(2 * n, tris, free, strength, data_weight=8.0)
    d = np.zeros((2 * n, 3))
    d[[n // 2, n + n // 2], 1] = 1.0
    u = sheet.relax(d)[:n, 1]
    assert u[n // 2] > 0.5 and u[0] == 0 and u[n - 1] == 0
    assert np.all(np.diff(u[: n // 2 + 1]) >= -1e-12) and np.all(np.diff(u[n // 2:]) <= 1e-12)


def test_neutral_state_is_the_rest_face(rig):
    np.testing.assert_allclose(rig.deform(rig.neutral()), rig.rest, atol=1e-6)


def test_jaw_opens_rigidly_about_the_tmj(rig, fdps):
    st = rig.neutral()
    st.jaw_open = 0.4
    v = rig.deform(st)
    teeth = np.arange(*rig.mesh.groups["teeth"])
    moved = np.linalg.norm(v[teeth] - rig.rest[teeth], axis=1)
    lower = teeth[moved > 1e-6]
    upper = teeth[moved <= 1e-6]
    assert len(lower) > 1000 and len(upper) > 1000  # upper teeth stay with the skull
    # lower teeth move as one body: pairwise distances kept
    sample = lower[::37]
    d0 = np.linalg.norm(rig.rest[sample][:, None] - rig.rest[sample][None], axis=2)
    d1 = np.linalg.norm(v[sample][:, None] - v[sample][None], axis=2)
    np.testing.assert_allclose(d1, d0, atol=1e-6)
    chin = fdps.index("2.1")
    assert fdps.positions(v)[chin, 1] < fdps.positions(rig.rest)[chin, 1] - 15


def test_head_turn_is_each_vertex_turned_by_its_share(rig, rng):
    """The head's one-matrix fast path equals turning every vertex by its own
    weighted angles about x, then y, then z (the neck blends to the body)."""
    from studio.animation.rig import rotate_weighted

    for _ in range(3):
        st = rig.neutral()
        st.head = rng.uniform(-0.2, 0.2, 3)
        st.jaw_open = 0.1
        v = rig.deform(st)
        ref_state = rig.neutral()
        ref_state.jaw_open = 0.1
        ref = rig.deform(ref_state)
        sel = np.flatnonzero(rig.head_weight > 0)
        moved = ref[sel]
        for axis, angle in zip(np.eye(3), st.head):
            moved = rotate_weighted(moved, rig.head_pivot, axis, rig.head_weight[sel] * angle)
        ref[sel] = moved
        np.testing.assert_allclose(v, ref, atol=1e-9)
    body = rig.head_weight == 0
    assert body.any() and np.allclose(v[body], rig.rest[body])


def test_joints_only_rig_has_the_full_rigs_jaw(mesh, rig):
    light = FaceRig(mesh.vertices, build=False)
    np.testing.assert_allclose(light.jaw_pivot, rig.jaw_pivot)
    np.testing.assert_allclose(light.jaw_axis, rig.jaw_axis)
    assert not hasattr(light, "basis")


def test_eyes_turn_rigidly_and_lids_close(rig, fdps):
    st = rig.neutral()
    st.eye_yaw[:] = 0.3
    st.lid_close[:] = [1.0, 1.0, 0.0, 0.0]
    v = rig.deform(st)
    for ball in rig.eyeballs:
        d0 = np.linalg.norm(rig.rest[ball][::20, None] - rig.rest[ball][None, ::20], axis=2)
        d1 = np.linalg.norm(v[ball][::20, None] - v[ball][None, ::20], axis=2)
        np.testing.assert_allclose(d1, d0, atol=1e-6)
    p0, p1 = fdps.positions(rig.rest), fdps.positions(v)
    gap0 = p0[fdps.index("3.1"), 1] - p0[fdps.index("3.3"), 1]
    gap1 = p1[fdps.index("3.1"), 1] - p1[fdps.index("3.3"), 1]
    assert gap0 > 8 and gap1 < 1.5
    assert p1[fdps.index("3.5"), 0] > p0[fdps.index("3.5"), 0] + 3  # pupil turned to the subject's left


@pytest.mark.slow
def test_muscles_follow_the_calibration(studio):
    face = studio.random_faces(1, seed=21, sigma=2.5)[0]
    rig = FaceRig(face.vertices)
    k = rig.muscle_names.index("zygomatic_major_left")
    d = rig.basis[k].astype(float)
    corner = rig.fdps.selector[rig.fdps.index("8.3")].indices[0]
    assert np.linalg.norm(d[corner]) > 3 and d[corner, 0] > 0 and d[corner, 1] > 0  # up and out


def test_rig_rejects_bad_input(mesh, rig):
    with pytest.raises(StudioError, match="shape"):
        FaceRig(mesh.vertices[:10])
    st = rig.neutral()
    st.contractions = np.zeros(3)
    with pytest.raises(StudioError, match="contractions"):
        rig.deform(st)


def test_edges_of_is_every_undirected_edge_once_in_order():
    rng = np.random.default_rng(11)
    for _ in range(50):
        tris = rng.integers(0, rng.integers(3, 60), (rng.integers(1, 80), 3))
        want = sorted({tuple(sorted((int(t[a]), int(t[b])))) for t in tris for a, b in ((0, 1), (1, 2), (2, 0))})
        got = edges_of(tris)
        assert got.dtype == tris.dtype and [tuple(e) for e in got.tolist()] == want
    assert edges_of(np.zeros((0, 3), dtype=np.int32)).shape == (0, 2)


@pytest.mark.slow
def test_the_muscle_fit_reports_each_unit_as_it_goes(studio, monkeypatch):
    """``face-studio fit-muscles`` runs for minutes: its job calls back after every unit."""
    from studio.animation import fit
    from studio.jobs import fit_muscles

    units = fit.load_action_units()[:2]
    monkeypatch.setattr(fit, "load_action_units", lambda: units)
    seen = []
    run = fit_muscles.run(studio, progress=lambda done, total, au: seen.append((done, total, au)))
    assert seen == [(0, 2, ""), (1, 2, units[0].au), (2, 2, units[1].au)]
    assert units[0].au in run.table and run.written is None
