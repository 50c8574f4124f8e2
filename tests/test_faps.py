"""The MPEG-4 FAP layer, .fap files, expressions, visemes and trajectories."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studio.animation.animate import FaceAnimator
from studio.animation.checks import CollisionChecker
from studio.animation.faps import EXPRESSIONS, FapFrame, check_frame, load_faps, load_visemes
from studio.animation.trajectory import Trajectory
from studio.formats.trajectory_file import parse_trajectory, read_trajectory, write_trajectory
from studio.base.errors import DataFileError, StudioError
from studio.animation.track import FapTrack
from studio.formats.fap_file import fap_text, parse_fap, read_fap, write_fap


@pytest.fixture(scope="module")
def faces(studio):
    """Three differently shaped faces and their animators."""
    picked = studio.random_faces(3, seed=5, sigma=3.0)
    return [(f, FaceAnimator(f.vertices)) for f in picked]


@pytest.fixture(scope="module")
def generic_animator(mesh):
    return FaceAnimator(mesh.vertices)


def test_all_68_faps_are_defined():
    faps = load_faps()
    assert [f.number for f in faps] == list(range(3, 69))
    assert faps[0].name == "open_jaw" and faps[0].unit == "MNS" and faps[0].points == ("2.1",)
    assert {f.unit for f in faps} == {"MNS", "MW", "ENS", "ES", "IRISD", "AU"}
    assert sorted(load_visemes()) == list(range(1, 15))


def _track(values: dict, frames: int = 1, fps: float = 25.0) -> FapTrack:
    t = FapTrack.empty(frames, fps)
    for number, v in values.items():
        t.values[:, number] = v
    return t


def _fdp_motion(animator, track):
    rig = animator.rig
    p0 = rig.fdps.positions(rig.rest)
    return [rig.fdps.positions(v) - p0 for v in animator.frames(track)]


@pytest.mark.slow
def test_open_jaw_moves_the_chin_by_its_value_in_mns(faces):
    for face, animator in faces:
        motion = _fdp_motion(animator, _track({3: 600}))[0]
        drop = -motion[animator.rig.fdps.index("2.1"), 1]
        assert drop == pytest.approx(600 * animator.rig.fapu.units["MNS"], rel=0.02)


@pytest.mark.slow
def test_eyelid_pair_summing_to_1024_closes_the_eye(faces):
    face, animator = faces[0]
    f = animator.rig.fdps
    v = next(animator.frames(_track({19: 700, 21: 324})))
    p = f.positions(v)
    assert abs(p[f.index("3.1"), 1] - p[f.index("3.3"), 1]) < 1.0


@pytest.mark.slow
def test_point_faps_move_their_points(generic_animator):
    f = generic_animator.rig.fdps
    mns = generic_animator.rig.fapu.units["MNS"]
    motion = _fdp_motion(generic_animator, _track({12: 300, 59: 300}))[0]
    assert motion[f.index("2.4"), 1] == pytest.approx(300 * mns, rel=0.35)
    assert motion[f.index("8.3"), 1] == pytest.approx(300 * mns, rel=0.35)
    motion = _fdp_motion(generic_animator, _track({31: 120, 32: 120}))[0]  # inner brows up
    ens = generic_animator.rig.fapu.units["ENS"]
    assert motion[f.index("4.1"), 1] == pytest.approx(120 * ens, rel=0.35)


@pytest.mark.slow
def test_faps_beyond_the_muscles_range_saturate(generic_animator):
    """Asking more than the muscles can give moves the point as far as they go, no farther."""
    f = generic_animator.rig.fdps
    k = f.index("4.1")
    lifts = [_fdp_motion(generic_animator, _track({31: v}))[0][k, 1] for v in (100, 400, 4000)]
    assert 0 < lifts[0] < lifts[1] <= lifts[2] + 1e-9
    assert lifts[2] == pytest.approx(lifts[1], abs=0.5)  # saturated already at 400 ENS (about 19 mm)
    assert lifts[2] < 15.0


@pytest.mark.slow
def test_the_same_fap_stream_moves_every_face_alike_in_fapu(faces):
    track = _track({3: 400, 12: 150, 13: 150, 19: 300, 20: 300, 31: 200, 32: 200, 53: 80, 54: 80})
    per_face = []
    for face, animator in faces:
        rig = animator.rig
        m = _fdp_motion(animator, track)[0]
        u = rig.fapu.units
        f = rig.fdps
        per_face.append(np.array([
            -m[f.index("2.1"), 1] / u["MNS"], m[f.index("2.4"), 1] / u["MNS"], -m[f.index("3.1"), 1] / u["IRISD"],
            m[f.index("4.1"), 1] / u["ENS"], m[f.index("8.3"), 0] / u["MW"]]))
    per_face = np.array(per_face)
    ref = per_face.mean(axis=0)
    assert np.all(np.abs(per_face - ref) <= 0.10 * np.abs(ref) + 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name", EXPRESSIONS)
def test_expressions_do_not_collide(faces, name):
    for face, animator in faces:
        v = animator.expression(name, 63)
        closed = name in ("joy", "sadness", "anger", "disgust")
        report = CollisionChecker(animator.rig).check(v, lips_closed=closed)
        assert report.ok, f"{name}: {report.problems}"
        assert np.abs(v - animator.rig.rest).max() > 2.0  # the face really moved


@pytest.mark.slow
def test_jaw_fully_open_does_not_collide(faces):
    for face, animator in faces:
        v = next(animator.frames(_track({3: 1080})))
        report = CollisionChecker(animator.rig).check(v)
        assert report.ok, report.problems


@pytest.mark.slow
def test_visemes_shape_the_mouth(generic_animator):
    f = generic_animator.rig.fdps
    gap = lambda v: f.positions(v)[f.index("2.2"), 1] - f.positions(v)[f.index("2.3"), 1]  # noqa: E731
    width = lambda v: f.positions(v)[f.index("8.3"), 0] - f.positions(v)[f.index("8.4"), 0]  # noqa: E731
    rest = generic_animator.rig.rest
    assert gap(generic_animator.viseme(10)) > gap(rest) + 8  # A: wide open
    assert gap(generic_animator.viseme(1)) < gap(rest) + 0.5  # p b m: closed
    assert width(generic_animator.viseme(14)) < width(rest) - 3  # U: rounded, narrow
    assert width(generic_animator.viseme(12)) > width(rest) + 2  # I: spread


@pytest.mark.slow
def test_expression_arguments_are_checked(generic_animator):
    with pytest.raises(StudioError, match="unknown expression 'glee'"):
        generic_animator.expression("glee")
    with pytest.raises(StudioError, match="intensity must be 0..63"):
        generic_animator.expression("joy", 90)
    with pytest.raises(StudioError, match="unknown viseme 15"):
        generic_animator.viseme(15)


FAP_OK = """# a comment
2.1 test 25 2
0 0 1 0 0 0 0 0 0 0 0 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 300 120
1 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
1 10 0 63 1 1 40 0 0 0 1
"""


def test_fap_file_parses_and_holds_unmasked_values():
    t = parse_fap(FAP_OK)
    assert len(t) == 2 and t.fps == 25
    assert t.values[0, 3] == 300 and t.values[0, 12] == 120
    assert t.values[1, 3] == 300  # not masked in frame 1: held
    assert tuple(t.visemes[1]) == (10, 0, 63) and tuple(t.expressions[1]) == (1, 40, 0, 0)


def test_fap_file_round_trip(tmp_path):
    t = parse_fap(FAP_OK)
    back = read_fap(write_fap(tmp_path / "a.fap", t))
    np.testing.assert_array_equal(back.values, t.values)
    np.testing.assert_array_equal(back.visemes, t.visemes)
    np.testing.assert_array_equal(back.expressions, t.expressions)
    assert fap_text(back) == fap_text(t)


@pytest.mark.parametrize("text, message", [
    ("", "empty"),
    ("2.1 x 25\n", "header must be"),
    ("2.1 x 0 1\n" + "0 " * 68 + "\n0\n", "fps must be"),
    ("2.1 x -5 1\n" + "0 " * 68 + "\n0\n", "fps must be"),
    ("2.1 x 25 2\n" + "0 " * 68 + "\n0\n", "promises 2 frames"),
    ("2.1 x 25 1\n" + "0 " * 67 + "\n0\n", "has 68 flags, this one 67"),
    ("2.1 x 25 1\n" + "0 0 1" + " 0" * 65 + "\n0\n", "asks for 1 values"),
    ("2.1 x 25 1\n" + "0 0 1" + " 0" * 65 + "\n0 abc\n", "is not a number"),
    ("2.1 x 25 1\n" + "0 0 2" + " 0" * 65 + "\n0 5\n", "must be 0 or 1"),
    ("2.1 x 25 1\n" + "0 0 1" + " 0" * 65 + "\n0 5 6\n", "asks for 1 values"),
    ("2.1 x 25 1\n" + "0 0 1" + " 0" * 65 + "\nx 5\n", "frame number"),
    ("2.1 x fast 1\n", "must be numbers"),
])
def test_malformed_fap_files(text, message):
    with pytest.raises(DataFileError, match=message):
        parse_fap(text)


def test_out_of_range_values_are_clamped_with_a_warning():
    frame = FapFrame.neutral()
    frame.values[3] = -50  # open_jaw is unidirectional
    frame.values[4] = 1e7
    checked, warnings = check_frame(frame)
    assert checked.values[3] == 0 and checked.values[4] == 4096
    assert len(warnings) == 2 and "clamped" in warnings[0]


@pytest.mark.parametrize("viseme, expression, message", [
    ((15, 0, 0), (0, 0, 0, 0), "viseme_select"), ((1, 0, 64), (0, 0, 0, 0), "viseme_blend"),
    ((0, 0, 0), (7, 10, 0, 0), "expression_select"), ((0, 0, 0), (1, 70, 0, 0), "intensity"),
])
def test_high_level_faps_out_of_range(viseme, expression, message):
    frame = FapFrame(np.zeros(69), viseme, expression)
    with pytest.raises(StudioError, match=message):
        check_frame(frame)


@pytest.mark.slow
def test_trajectory_reproduces_feature_point_motion(generic_animator, tmp_path):
    rig = generic_animator.rig
    f = rig.fdps
    ids = ("2.1", "2.2", "2.3", "2.4", "2.5", "8.1", "8.2", "8.3", "8.4", "4.1", "4.2", "4.3", "4.4",
           "3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "9.15", "5.1", "5.2")
    rows = [f.index(i) for i in ids]
    neutral = f.positions(rig.rest)[rows]
    frames = []
    for k in range(4):
        st = rig.neutral()
        st.jaw_open = 0.08 * k
        st.contractions[rig.muscle_names.index("zygomatic_major_left")] = 0.25 * k
        st.contractions[rig.muscle_names.index("frontalis_inner_left")] = 0.2 * k
        frames.append(f.positions(rig.deform(st))[rows])
    traj = Trajectory(fps=60.0, points=ids, neutral=neutral, frames=np.array(frames))
    path = write_trajectory(tmp_path / "t.json", traj)
    loaded = read_trajectory(path)
    states = list(generic_animator.trajectory_states(loaded))
    for k, st in enumerate(states):
        got = f.positions(rig.deform(st))[rows]
        assert np.abs(got - frames[k]).max() < 1.5
    assert states[3].jaw_open == pytest.approx(0.24, abs=0.02)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["frames"][1].pop(), "a point is missing"),
    (lambda d: d["frames"][0][0].pop(), "x, y, z|a value is missing"),
    (lambda d: d.update(points=d["points"][:-1] + ["99.9"]), "unknown feature point"),
    (lambda d: d.update(fps=0), "fps must be"),
    (lambda d: d.update(format="other"), "not a face-studio-trajectory"),
    (lambda d: d["frames"][0][0].__setitem__(0, None), "a value is missing|NaN"),
])
def test_bad_trajectories(mutate, message):
    doc = {"format": "face-studio-trajectory", "format_version": 1, "units": "mm", "fps": 60,
           "points": ["2.1", "8.3"], "frames": [[[0, 0, 0], [1, 1, 1]], [[0, 0, 0], [1, 1, 1]]]}
    mutate(doc)
    with pytest.raises(DataFileError, match=message):
        parse_trajectory(json.loads(json.dumps(doc)))
