"""The single-photo generator: reading photos and landmark files, and the
landmark fit (synthetic faces with known answers)."""

from __future__ import annotations

import io
import json
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from studio.base.errors import StudioError
from studio.photo.fit import JAW, FitView, LandmarkModel, fit_landmarks, fit_views
from studio.photo.image import read_photo
from studio.formats.landmark_file import landmarks_document, pts_text, read_landmarks
from studio.photo.synthetic import similarity_aligned, synthetic_face, synthetic_front_and_profile

FACE_GROUPS = ("2", "3", "4", "5", "8", "9")


@pytest.fixture(scope="module")
def lmodel(studio):
    return LandmarkModel(studio.mesh)


def _jpeg(img: Image.Image, **kw) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="JPEG", **kw)
    return buf.getvalue()


def _gradient(w=120, h=90, mode="RGB") -> Image.Image:
    arr = np.zeros((h, w, 3), np.uint8)
    arr[..., 0] = np.linspace(0, 255, w)[None]
    arr[..., 1] = np.linspace(0, 255, h)[:, None]
    return Image.fromarray(arr).convert(mode)


# --- photos ---------------------------------------------------------------------
def test_reads_rgb_grey_cmyk_and_rgba(tmp_path):
    for mode in ("RGB", "L", "CMYK"):
        p = read_photo(_jpeg(_gradient(mode=mode)), name=f"x.{mode}.jpg")
        assert p.pixels.shape == (90, 120, 3) and p.pixels.dtype == np.uint8
    rgba = _gradient().convert("RGBA")
    rgba.putalpha(0)  # fully transparent: shown over white
    buf = io.BytesIO()
    rgba.save(buf, format="PNG")
    assert (read_photo(buf.getvalue(), name="a.png").pixels == 255).all()


def test_exif_rotation_is_applied():
    img = _gradient(120, 90)
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    p = read_photo(_jpeg(img, exif=exif.tobytes()), name="r.jpg")
    assert p.size == (90, 120)


def test_focal_length_from_exif():
    exif = Image.Exif()
    exif.get_ifd(0x8769)[41989] = 36  # 36 mm equivalent: focal length = the long side
    p = read_photo(_jpeg(_gradient(), exif=exif.tobytes()), name="f.jpg")
    assert p.focal_px == pytest.approx(120.0)


def _bomb_png(w: int, h: int) -> bytes:
    """A PNG that claims w x h pixels (its data is not even there)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("data, message", [
    (b"this is not an image", "not an image"),
    (b"", "not an image"),
    (_bomb_png(10_000, 6_000), "60 megapixels; photos may have at most 50"),
    (_bomb_png(100_000, 100_000), "megapixels"),
])
def test_bad_photos_are_named(data, message):
    with pytest.raises(StudioError, match=message):
        read_photo(data, name="bad.png")


def test_truncated_and_tiny_photos():
    data = _jpeg(_gradient(400, 300))
    with pytest.raises(StudioError, match="broken or truncated"):
        read_photo(data[: len(data) // 2], name="cut.jpg")
    with pytest.raises(StudioError, match="too small"):
        read_photo(_jpeg(_gradient(20, 20)), name="tiny.jpg")


def test_missing_and_folder(tmp_path):
    with pytest.raises(StudioError, match="not found"):
        read_photo(tmp_path / "nope.jpg")
    with pytest.raises(StudioError, match="folder"):
        read_photo(tmp_path)


# --- landmark files ---------------------------------------------------------------
def _face_points(rng) -> np.ndarray:
    p = rng.uniform(100, 300, (68, 2))
    p[36], p[45] = (120, 150), (280, 150)
    return p


def test_pts_and_json_round_trip(tmp_path, rng):
    p = _face_points(rng)
    (tmp_path / "a.pts").write_text(pts_text(p))
    np.testing.assert_allclose(read_landmarks(tmp_path / "a.pts"), p, atol=1e-3)
    (tmp_path / "a.json").write_text(json.dumps(landmarks_document(p)))
    np.testing.assert_allclose(read_landmarks(tmp_path / "a.json", image_size=(400, 400)), p, atol=1e-3)


def test_pts_counts_from_one(tmp_path):
    text = "version: 1\nn_points: 68\n{\n" + "".join(f"{1 + k} {11 + k}\n" for k in range(68)) + "}\n"
    p = read_landmarks(text.encode(), name="x.pts")
    assert p[0].tolist() == [0.0, 10.0]


def test_menpo_ljson_is_y_x(rng):
    p = _face_points(rng)
    doc = {"version": 3, "groups": {"LJSON": {"landmarks": {"points": p[:, ::-1].tolist()}}}}
    np.testing.assert_allclose(read_landmarks(json.dumps(doc).encode(), name="m.ljson"), p)


@pytest.mark.parametrize("make, message", [
    (lambda p: pts_text(p).replace("n_points: 68", "n_points: 67").replace(pts_text(p).splitlines()[-2] + "\n", ""),
     "67"),
    (lambda p: json.dumps({"format": "face-studio-landmarks", "format_version": 1, "points": p[:67].tolist()}),
     "67 landmarks"),
    (lambda p: json.dumps({"format": "face-studio-landmarks", "format_version": 1,
                           "points": p.tolist()}).replace("[" + json.dumps(p[3].tolist())[1:], "[NaN, 1.0]", 1),
     "non-finite|NaN"),
    (lambda p: json.dumps({"format": "face-studio-landmarks", "format_version": 2, "points": p.tolist()}),
     "format_version"),
    (lambda p: "{ not json", "malformed or truncated JSON|'format' must be"),
    (lambda p: json.dumps({"format": "face-studio-landmarks", "format_version": 1, "points": (p + 900).tolist()}),
     "outside the 400x400 image"),
    (lambda p: pts_text(p).replace("{", "").replace("}", ""), "no \\{"),
])
def test_bad_landmark_files(make, message, rng):
    p = _face_points(rng)
    text = make(p)
    name = "bad.pts" if text.startswith("version") else "bad.json"
    with pytest.raises(StudioError, match=message):
        read_landmarks(text.encode(), image_size=(400, 400), name=name)


def test_landmark_file_kinds(tmp_path):
    with pytest.raises(StudioError, match=".pts or .json"):
        read_landmarks(b"1 2", name="x.txt")
    with pytest.raises(StudioError, match="UTF-8"):
        read_landmarks(b"\xff\xfe\x00", name="x.pts")
    with pytest.raises(StudioError, match="not found"):
        read_landmarks(tmp_path / "none.pts")


# --- the fit ------------------------------------------------------------------------
@pytest.mark.slow
def test_fit_reproduces_synthetic_faces(studio, lmodel, rng):
    fdps = studio.feature_points
    rows = [i for i, pid in enumerate(fdps.ids) if pid.split(".")[0] in FACE_GROUPS]
    mean_face = fdps.positions(studio.mesh.vertices)[rows]
    fit_err, base_err, reproj = [], [], []
    for _ in range(20):
        s = synthetic_face(lmodel, rng)
        f = fit_landmarks(lmodel, s.landmarks)
        true = fdps.positions(s.neutral)[rows]
        got = fdps.positions(studio.mesh.identity_vertices(f.identity))[rows]
        fit_err.append(np.linalg.norm(similarity_aligned(got, true) - true, axis=1).mean())
        base_err.append(np.linalg.norm(similarity_aligned(mean_face, true) - true, axis=1).mean())
        err = np.linalg.norm(f.reprojected - s.landmarks, axis=1)
        reproj.append((np.sqrt((err[17:] ** 2).mean()), err[list(JAW)].mean()))
    inner, contour = np.mean(reproj, axis=0)
    assert inner < 2.5  # RMS pixels of points 17-67, with 1 px noise
    # contour landmarks match the nearest outline vertex: a few pixels along the outline remain
    assert contour < 6.0
    assert np.mean(fit_err) < 1.6  # mm (benchmark: 100 faces, target 1.5)
    assert np.mean(fit_err) < 0.65 * np.mean(base_err)


def test_fit_recovers_the_pose(lmodel, rng):
    s = synthetic_face(lmodel, rng, noise_px=0.0)
    f = fit_landmarks(lmodel, s.landmarks)
    angle = np.degrees(np.arccos(np.clip((np.trace(f.rotation @ s.rotation.T) - 1) / 2, -1, 1)))
    assert angle < 4.0


def test_fit_is_invariant_to_image_rotation_and_shift(lmodel, rng):
    s = synthetic_face(lmodel, rng)
    f = fit_landmarks(lmodel, s.landmarks)
    a = np.radians(25.0)
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = (s.landmarks - 500.0) @ turn.T + np.array([800.0, 300.0])
    g = fit_landmarks(lmodel, moved)
    np.testing.assert_allclose(g.identity, f.identity, atol=0.05)
    np.testing.assert_allclose(g.reprojected, (f.reprojected - 500.0) @ turn.T + np.array([800.0, 300.0]), atol=0.05)


def test_fit_keeps_weights_in_range(lmodel, rng):
    s = synthetic_face(lmodel, rng)
    noisy = s.landmarks + rng.normal(0, 15.0, s.landmarks.shape)
    f = fit_landmarks(lmodel, noisy)
    assert np.abs(f.identity).max() <= 4.0 + 1e-9
    assert f.expression.min() >= 0.0 and f.expression.max() <= 1.0


@pytest.mark.parametrize("points, message", [
    (np.zeros((67, 2)), "68 finite"),
    (np.full((68, 2), np.nan), "68 finite"),
    (np.ones((68, 2)), "coincide"),
])
def test_fit_rejects_bad_landmarks(lmodel, points, message):
    with pytest.raises(StudioError, match=message):
        fit_landmarks(lmodel, points)


# --- the eigen-encoding first estimate ---------------------------------------------
@pytest.mark.slow
def test_encoding_ignores_position_size_and_roll(studio, lmodel, rng):
    enc = studio.photo_encoder
    s = synthetic_face(lmodel, rng, yaw_max=0, pitch_max=0)
    a = np.radians(20.0)
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = 2.5 * s.landmarks @ turn.T + np.array([40.0, -300.0])
    np.testing.assert_allclose(enc.code(moved), enc.code(s.landmarks), atol=1e-6)


@pytest.mark.slow
def test_encoding_beats_the_mean_face_on_model_faces(studio, lmodel, rng):
    enc, fdps, mesh = studio.photo_encoder, studio.feature_points, studio.mesh
    rows = [i for i, pid in enumerate(fdps.ids) if pid.split(".")[0] in FACE_GROUPS]
    mean_face = fdps.positions(mesh.vertices)[rows]
    err = {"mean": [], "encoder": [], "fit": [], "fit from encoder": []}

    def e(points, true):
        return np.linalg.norm(similarity_aligned(points, true) - true, axis=1).mean()
    for _ in range(15):
        s = synthetic_face(lmodel, rng)
        true = fdps.positions(s.neutral)[rows]
        first = enc.estimate(s.landmarks)[1]
        err["mean"].append(e(mean_face, true))
        err["encoder"].append(e(fdps.positions(mesh.identity_vertices(first))[rows], true))
        err["fit"].append(e(fdps.positions(mesh.identity_vertices(fit_landmarks(lmodel, s.landmarks).identity))[rows],
                            true))
        f = fit_landmarks(lmodel, s.landmarks, start=first)
        err["fit from encoder"].append(e(fdps.positions(mesh.identity_vertices(f.identity))[rows], true))
    m = {k: float(np.mean(v)) for k, v in err.items()}
    assert m["encoder"] < 0.85 * m["mean"]
    assert m["fit from encoder"] < 0.7 * m["mean"] and m["fit"] < 0.7 * m["mean"]


@pytest.mark.slow
def test_a_profile_photo_improves_the_depth(studio, lmodel, rng):
    """Front and profile of one person, fitted with one identity (after
    Fratarcangeli et al.), recover the face better than the front alone."""
    fdps = studio.feature_points
    rows = [i for i, pid in enumerate(fdps.ids) if pid.split(".")[0] in FACE_GROUPS]
    alone, both, depth_alone, depth_both = [], [], [], []
    for _ in range(16):
        front, side = synthetic_front_and_profile(lmodel, rng)
        assert 25 <= np.isfinite(side.landmarks[:, 0]).sum() <= 50
        true = fdps.positions(front.neutral)[rows]
        one = fit_landmarks(lmodel, front.landmarks)
        two = fit_views(lmodel, [FitView(front.landmarks), FitView(side.landmarks)])
        assert np.array_equal(two[0].identity, two[1].identity)
        off = np.degrees(np.arccos(np.clip((np.trace(two[1].rotation @ side.rotation.T) - 1) / 2, -1, 1)))
        assert off < 20.0  # degrees from the true profile pose (median about 4)
        for fit, err, depth in ((one, alone, depth_alone), (two[0], both, depth_both)):
            got = similarity_aligned(fdps.positions(studio.mesh.identity_vertices(fit.identity))[rows], true)
            err.append(np.linalg.norm(got - true, axis=1).mean())
            depth.append(np.abs(got[:, 2] - true[:, 2]).mean())
    assert np.mean(both) < 0.95 * np.mean(alone)
    assert np.mean(depth_both) < 0.92 * np.mean(depth_alone)


def test_fit_views_checks_its_views(lmodel, rng):
    front, side = synthetic_front_and_profile(lmodel, rng)
    few = side.landmarks.copy()
    few[np.flatnonzero(np.isfinite(few[:, 0]))[8:]] = np.nan
    with pytest.raises(StudioError, match="view 1: landmarks: 8 points seen; a fit needs at least 12"):
        fit_views(lmodel, [FitView(front.landmarks), FitView(few)])
    with pytest.raises(StudioError, match="68 .x, y. pairs"):
        fit_views(lmodel, [FitView(front.landmarks[:60])])


def test_dlib_detector_is_opt_in_and_says_so(monkeypatch):
    import sys

    from studio.photo import detect

    assert "dlib" in detect.backends() and detect.backends()[0] == "mediapipe"
    monkeypatch.setitem(sys.modules, "dlib", None)  # as if not installed
    monkeypatch.setattr(detect, "_instances", {})
    with pytest.raises(StudioError, match="non-commercial use only"):
        detect.detect_faces(np.zeros((64, 64, 3), np.uint8), "dlib")


def test_dlib_detector_finds_a_rendered_face(studio):
    pytest.importorskip("dlib", reason="the opt-in dlib extra is not installed")
    face = studio.random_faces(1, seed=5, sigma=1.5)[0]
    r = studio.renderer.render(face.vertices, "front", 512)
    from studio.photo.detect import detect_faces

    found = detect_faces(r.color, "dlib")
    assert len(found) == 1 and found[0].backend == "dlib"
    truth, _ = r.project(face.vertices[studio.mesh.landmarks68])
    iod = np.linalg.norm(truth[36] - truth[45])
    assert np.linalg.norm(found[0].landmarks[36:48] - (truth[36:48] - 0.5), axis=1).mean() < 0.08 * iod


def test_hair_over_the_forehead_is_not_baked(studio):
    from studio.photo.texture import _face_region, _forehead_skin

    face = studio.random_faces(1, seed=8, sigma=1.5)[0]
    r = studio.renderer.render(face.vertices, "front", 512)
    lm, _ = r.project(face.vertices[studio.mesh.landmarks68])
    lm = lm - 0.5
    h, w = r.color.shape[:2]
    region = _face_region(lm, h, w)
    pixels = r.color.copy()
    brow_top = lm[17:27, 1].min()
    nose = np.linalg.norm(lm[27] - lm[33])
    fringe = slice(int(brow_top - 0.45 * nose), int(brow_top - 0.1 * nose))  # rows of a dark fringe
    pixels[fringe] = (70, 45, 25)
    kept = _forehead_skin(pixels, lm, region)
    in_fringe = region[fringe] > 0.99
    assert in_fringe.sum() > 200 and kept[fringe][in_fringe].max() < 0.05  # the hair is left out
    cheeks = slice(int(lm[[36, 45], 1].max()) + 5, int(lm[[48, 54], 1].min()) - 5)
    np.testing.assert_array_equal(kept[cheeks], region[cheeks])  # below the brows: untouched
    # the bare forehead (the render's own skin) is kept
    assert np.array_equal(_forehead_skin(r.color, lm, region) > 0.9, region > 0.9)


def test_the_face_region_is_the_whole_photos_distance_transform():
    """The region's distances are computed in the outline's box only: the same
    values as the whole photo's transform, faces off the photo's edges included."""
    from PIL import ImageDraw
    from scipy.ndimage import distance_transform_edt

    from studio.photo.texture import _face_region

    rng = np.random.default_rng(11)
    h, w = 300, 280
    t = np.linspace(0.1 * np.pi, 0.9 * np.pi, 17)
    for _ in range(25):
        centre, r = rng.uniform(-40, 320, 2), rng.uniform(15, 200)
        lm = np.tile(centre, (68, 1))
        lm[:17] += r * np.c_[-np.cos(t), np.sin(t)] + rng.normal(0, 3, (17, 2))
        lm[17:27] += np.c_[np.linspace(-0.7 * r, 0.7 * r, 10), np.full(10, -0.3 * r)]
        lm[27] += [0, -0.2 * r]
        lm[33] += [0, 0.3 * r]
        lm[36] += [-0.4 * r, -0.1 * r]
        lm[45] += [0.4 * r, -0.1 * r]
        outline = np.r_[lm[1:16], lm[26:16:-1] + 0.5 * (lm[27] - lm[33])]
        mask = Image.new("L", (w, h), 0)
        ImageDraw.Draw(mask).polygon([tuple(p) for p in outline], fill=255)
        feather = max(2.0, 0.04 * np.linalg.norm(lm[36] - lm[45]))
        whole = np.clip(distance_transform_edt(np.asarray(mask) > 0) / feather, 0.0, 1.0)
        np.testing.assert_array_equal(_face_region(lm, h, w), whole)
