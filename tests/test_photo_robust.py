"""The photo path against what breaks it: a landmark detector whose native code
aborts (contained in the detector's worker process), the detector's C++ log
lines (kept off the terminal), and landmarks that are not a face's (refused,
or kept with a warning in the grey zone)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from studio.cli import main
from studio.base.errors import StudioError
from studio.formats.fdp_file import read_fdp_file
from studio.photo import detect
from studio.photo.image import Photo
from studio.formats.landmark_file import pts_text
from studio.generators.photo import NME_REFUSE, NME_WARN, check_plausible, fit_photo, turn_deg
from studio.photo.synthetic import rotation_yaw_pitch, synthetic_face

from test_photo_cli import needs_detector  # the detector, or a skip (CI requires it)

#: landmarks the fixed test backend "finds" (a face-shaped set is not needed: detection only)
FIXED = np.c_[np.linspace(10.0, 50.0, 68), np.linspace(12.0, 40.0, 68)]


# --- test-only backends: module-level factories, so that the worker can unpickle them --------
def _aborting_backend():
    """A backend whose native code aborts the process, as MediaPipe's did on a 32,768-pixel side."""
    def run(image):
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core file left behind
        os.abort()

    return run


def _fixed_backend():
    return lambda image: [FIXED.copy()]


def _refusing_backend():
    def run(image):
        raise StudioError("this backend refuses every photo")

    return run


def _warning_backend():
    def run(image):
        warnings.warn("a warning raised inside the worker", UserWarning, stacklevel=1)
        return [FIXED.copy()]

    return run


@pytest.fixture
def test_backends(monkeypatch):
    for name, factory in (("test-abort", _aborting_backend), ("test-fixed", _fixed_backend),
                          ("test-refuse", _refusing_backend), ("test-warn", _warning_backend)):
        monkeypatch.setitem(detect._BACKENDS, name, factory)
    yield
    detect.close_worker()


IMAGE = np.zeros((64, 64, 3), np.uint8)


@pytest.mark.slow
def test_a_native_crash_in_the_worker_is_contained(test_backends):
    with pytest.raises(StudioError) as crash:
        detect.detect_faces(IMAGE, "test-abort", isolated=True)
    message = str(crash.value)
    assert "the landmark detector crashed on this photo" in message and "SIGABRT" in message
    assert "\n" not in message
    # this process lives on, and the next photo gets a new worker
    found = detect.detect_faces(IMAGE, "test-fixed", isolated=True)
    assert len(found) == 1 and np.array_equal(found[0].landmarks, FIXED)


def test_the_worker_hands_back_errors_and_warnings(test_backends):
    with pytest.raises(StudioError, match="this backend refuses every photo"):
        detect.detect_faces(IMAGE, "test-refuse", isolated=True)
    with pytest.warns(UserWarning, match="raised inside the worker"):
        found = detect.detect_faces(IMAGE, "test-warn", isolated=True)
    assert np.array_equal(found[0].landmarks, FIXED)


@pytest.mark.slow
def test_the_worker_starts_again_after_being_killed(test_backends):
    detect.detect_faces(IMAGE, "test-fixed", isolated=True)
    process = detect._WORKER._process
    os.kill(process.pid, signal.SIGKILL)
    process.wait(10)
    found = detect.detect_faces(IMAGE, "test-fixed", isolated=True)
    assert np.array_equal(found[0].landmarks, FIXED) and detect._WORKER._process is not process


def test_a_factory_that_does_not_pickle_runs_in_process(monkeypatch, caplog):
    monkeypatch.setitem(detect._BACKENDS, "test-local", lambda: (lambda image: [FIXED.copy()]))
    monkeypatch.setattr(detect, "_instances", {})
    found = detect.detect_faces(IMAGE, "test-local", isolated=True)
    assert np.array_equal(found[0].landmarks, FIXED) and "cannot run in a worker process" in caplog.text


@pytest.fixture(scope="module")
def rendered(studio, tmp_path_factory):
    """A rendered studio face (JPEG) and its true landmarks."""
    face = studio.random_faces(1, seed=77, sigma=2.0)[0]
    r = studio.renderer.render(face.vertices, "front", 512)
    path = tmp_path_factory.mktemp("robust") / "face.jpg"
    Image.fromarray(r.color).save(path, quality=92)
    uv, _ = r.project(face.vertices[studio.mesh.landmarks68])
    return path, r.color, uv - 0.5


@pytest.mark.slow
@pytest.mark.render
@needs_detector
def test_isolated_detection_gives_the_same_landmarks(rendered):
    _, pixels, _ = rendered
    here = detect.detect_faces(pixels, "mediapipe")
    there = detect.detect_faces(pixels, "mediapipe", isolated=True)
    assert len(here) == len(there) == 1
    np.testing.assert_array_equal(there[0].landmarks, here[0].landmarks)
    np.testing.assert_array_equal(there[0].box, here[0].box)


@pytest.mark.slow
@pytest.mark.render
@needs_detector
def test_mediapipe_aborting_on_a_wide_image_is_contained(rendered):
    # the image a 200000x32 upload became: MediaPipe/OpenCV abort (SIGABRT) on a side >= 32,768
    # (photo/image.py refuses such photos from their header; this is the detector's own limit)
    with pytest.raises(StudioError, match="crashed on this photo .mediapipe, signal SIGABRT") as crash:
        detect.detect_faces(np.zeros((32, 32768, 3), np.uint8), "mediapipe", isolated=True)
    assert "\n" not in str(crash.value)
    _, pixels, _ = rendered
    assert len(detect.detect_faces(pixels, "mediapipe", isolated=True)) == 1


@pytest.mark.slow
@pytest.mark.render
@needs_detector
def test_the_app_survives_a_detector_crash(rendered, monkeypatch):
    from studio.app import state

    path, _, _ = rendered
    data = path.read_bytes()
    with monkeypatch.context() as m:
        m.setitem(detect._BACKENDS, "mediapipe", _aborting_backend)  # the worker runs this factory
        with pytest.raises(StudioError, match="the landmark detector crashed on this photo"):
            state.photo_face(data, "crash.jpg", None, None, 0)
    face, result = state.photo_face(data, "crash.jpg", None, None, 0)  # the failure was not cached
    assert result.landmark_source == "mediapipe" and face.provenance.kind == "photo"


@pytest.mark.render
@pytest.mark.slow
@needs_detector
def test_the_photo_command_writes_nothing_on_stderr(rendered, tmp_path):
    path, _, _ = rendered
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    script = Path(sys.executable).with_name("face-studio")  # the installed command, as users run it
    command = [str(script)] if script.exists() else [sys.executable, "-m", "studio.cli"]
    done = subprocess.run(command + ["photo", str(path), "--out", str(tmp_path / "o"), "--formats", "fdp"],
                          capture_output=True, text=True, env=env, timeout=900, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no glog/absl "W0000 ..." or TensorFlow Lite "INFO: ..." lines
    assert "photo face from mediapipe landmarks" in done.stdout


# --- landmarks that are not a face's ---------------------------------------------------
SIZE = 1000  #: the synthetic faces' image (centred at 500, 500)


@pytest.fixture(scope="module")
def blank(tmp_path_factory):
    """A plain photo of SIZE x SIZE: given landmarks need no face in the pixels."""
    path = tmp_path_factory.mktemp("blank") / "plain.png"
    Image.new("RGB", (SIZE, SIZE), (170, 140, 120)).save(path)
    return path


def _noise(kind: str, seed: int, face: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.uniform(0, SIZE - 1, (68, 2))
    if kind == "blob":
        return np.clip(500 + rng.normal(0, 90, (68, 2)), 0, SIZE - 1)
    return face[rng.permutation(68)]  # a face's points in a random order


def _face_landmarks(studio, seed: int, **kw) -> np.ndarray:
    return synthetic_face(studio.landmark_model, np.random.default_rng(seed), **kw).landmarks


def run(capsys, *args):
    code = main(list(map(str, args)))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("kind, seed", [("uniform", 1), ("uniform", 2), ("blob", 3), ("shuffled", 4)])
def test_noise_landmarks_are_refused(capsys, studio, blank, tmp_path, kind, seed):
    pts = tmp_path / "noise.pts"
    pts.write_text(pts_text(_noise(kind, seed, _face_landmarks(studio, 5))))
    code, out, err = run(capsys, "photo", blank, "--landmarks", pts, "--out", tmp_path / "o")
    assert code == 2 and err.count("\n") == 1 and "do not fit a face" in err, err
    assert out == "" and not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.render
def test_face_landmarks_are_accepted_without_warnings(capsys, studio, blank, tmp_path):
    pts = tmp_path / "face.pts"
    pts.write_text(pts_text(_face_landmarks(studio, 6)))
    code, out, err = run(capsys, "photo", blank, "--landmarks", pts, "--out", tmp_path / "o", "--formats", "fdp")
    assert code == 0 and err == "", err
    assert json.loads((tmp_path / "o" / "fit.json").read_text())["warnings"] == []


#: a synthetic face's landmarks with Gaussian jitter of 0.1 eye distances (seed 16):
#: a face, badly marked; its reprojection error falls between NME_WARN and NME_REFUSE
JITTER_SEED = 16  # NME 0.113 (seeds 10-29 give 0.076-0.115)


def _jittered(studio) -> np.ndarray:
    face = _face_landmarks(studio, 7, yaw_max=10, pitch_max=5)
    iod = np.linalg.norm(face[36] - face[45])
    return face + np.random.default_rng(JITTER_SEED).normal(0, 0.1 * iod, face.shape)


@pytest.mark.slow
@pytest.mark.render
def test_badly_marked_landmarks_are_kept_with_a_warning(capsys, studio, blank, tmp_path):
    pts = tmp_path / "rough.pts"
    pts.write_text(pts_text(_jittered(studio)))
    code, out, err = run(capsys, "photo", blank, "--landmarks", pts, "--out", tmp_path / "o", "--formats", "fdp")
    assert code == 0, err
    assert err.startswith("face-studio: warning: plain.png: the landmarks fit a face poorly") and err.count("\n") == 1
    doc = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert NME_WARN < doc["nme"]["all_68"] < NME_REFUSE and len(doc["warnings"]) == 1
    # the face keeps the doubt in its provenance, and its file reads back
    assert read_fdp_file(tmp_path / "o" / "plain.fdp.json").generator["fit_warnings"] == doc["warnings"]


def _fit(studio, landmarks):
    photo = Photo(np.zeros((SIZE, SIZE, 3), np.uint8), "p.png")
    return fit_photo(studio.landmark_model, studio.feature_points, photo, landmarks,
                     encoder=studio.photo_encoder)


@pytest.mark.slow
def test_synthetic_faces_pass_the_check(studio):
    for seed in range(20, 30):
        result = _fit(studio, _face_landmarks(studio, seed, yaw_max=45, pitch_max=25, noise_px=2.0))
        assert result.warnings == () and result.nme() < NME_WARN / 2


@pytest.mark.slow
def test_a_head_turned_away_is_refused_and_a_far_turn_warned(studio):
    fit = _fit(studio, _face_landmarks(studio, 8)).fit
    away = dataclasses.replace(fit, rotation=rotation_yaw_pitch(0.0, -110.0))  # the tester's pitch -93 and more
    assert turn_deg(away) == pytest.approx(110.0)
    with pytest.raises(StudioError, match="turned 110 deg away from the camera"):
        check_plausible(away, "p.png")
    far = dataclasses.replace(fit, rotation=rotation_yaw_pitch(80.0, 0.0))
    (doubt,) = check_plausible(far, "p.png")
    assert "turned 80 deg" in doubt
    assert check_plausible(far, "p.png", profile=True) == ()  # a profile photo is meant to be turned
