"""Offscreen rendering, from any thread."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from studio.base.errors import StudioError
from studio.render.renderer import BACKGROUND, VIEWS, render_face

pytestmark = pytest.mark.render


def _head_fraction(color: np.ndarray) -> float:
    bg = np.round(np.array(BACKGROUND) * 255)
    return float((np.abs(color.astype(int) - bg).sum(axis=2) > 12).mean())


def test_renders_a_lit_head_in_each_view(mesh):
    images = {}
    for view in VIEWS:
        r = render_face(mesh.vertices, view, 128)
        assert r.color.shape == (128, 128, 3) and r.color.dtype == np.uint8
        assert 0.2 < _head_fraction(r.color) < 0.8
        skin = r.color[r.depth > 0]
        assert 90 < skin.mean() < 240  # lit, not black, not blown out
        images[view] = r.color
    assert np.abs(images["front"].astype(int) - images["profile"].astype(int)).mean() > 5


def test_feature_points_project_onto_the_face(mesh, fdps):
    r = render_face(mesh.vertices, "front", 256)
    pts = fdps.positions(mesh.vertices)
    uv, _ = r.project(pts)
    nose, chin, top = uv[fdps.index("9.3")], uv[fdps.index("2.1")], uv[fdps.index("11.4")]
    assert abs(nose[0] - 128) < 2 and top[1] < nose[1] < chin[1]
    seen = r.visible(pts)
    assert seen[fdps.index("9.3")] and seen[fdps.index("3.5")]
    assert not seen[fdps.index("11.6")] and not seen[fdps.index("6.2")]


def test_rendering_is_deterministic(mesh):
    a = render_face(mesh.vertices, "three_quarter", 96).color
    b = render_face(mesh.vertices.copy(), "three_quarter", 96).color
    assert np.array_equal(a, b)


def test_render_from_many_threads(mesh):
    # Streamlit calls from a new thread each session: the renderer must not care.
    results = []

    def job():
        results.append(render_face(mesh.vertices, "front", 64).color)

    threads = [threading.Thread(target=job) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    with ThreadPoolExecutor(max_workers=3) as pool:
        results += [f.result().color for f in [pool.submit(render_face, mesh.vertices, "front", 64) for _ in range(3)]]
    assert len(results) == 7 and all(np.array_equal(results[0], r) for r in results)


@pytest.mark.parametrize("kwargs, message", [
    ({"view": "top"}, "view must be"), ({"size": 8}, "size must be"), ({"size": 100000}, "size must be"),
])
def test_bad_render_arguments(mesh, kwargs, message):
    args = {"view": "front", "size": 64, **kwargs}
    with pytest.raises(StudioError, match=message):
        render_face(mesh.vertices, args["view"], args["size"])


def test_bad_vertices(mesh):
    with pytest.raises(StudioError, match="shape"):
        render_face(mesh.vertices[:100], "front", 64)
    bad = mesh.vertices.copy()
    bad[10] = np.nan
    with pytest.raises(StudioError, match="NaN"):
        render_face(bad, "front", 64)


def test_painted_brows_and_mouth(mesh, fdps):
    """Brows darken the skin along 4.1-4.3-4.5; the mouth darkens with depth; eyes keep their paint."""
    from studio.generic.painting import vertex_colors

    colors = vertex_colors(mesh, fdps)
    points = fdps.positions(mesh.vertices)
    luma = colors @ np.array([0.2126, 0.7152, 0.0722])
    brow = int(fdps.selector[fdps.index("4.1")].indices[0])
    forehead = int(np.argmin(np.linalg.norm(mesh.vertices[: mesh.groups["face"][1]]
                                            - (points[fdps.index("4.1")] + [0, 25, 0]), axis=1)))
    assert luma[brow] < 0.7 * luma[forehead]
    # symmetric paint: the mirrored vertex of each brow vertex is as dark
    right = int(fdps.selector[fdps.index("4.2")].indices[0])
    assert luma[right] == pytest.approx(luma[brow], abs=0.03)
    teeth = mesh.group_indices(("teeth",))
    z = mesh.vertices[teeth, 2]
    front, back = teeth[z > np.percentile(z, 90)], teeth[z < np.percentile(z, 10)]
    assert luma[back].mean() < 0.5 * luma[front].mean()
    white = np.array([1.0, 1.0, 1.0])
    assert not np.allclose(colors[mesh.group_indices(("iris_left",))], white)


def test_paint_settings_are_checked(tmp_path):
    from studio.base.errors import DataFileError
    from studio.base.paths import generic_face_dir
    from studio.generic.appearance import load_paint

    text = (generic_face_dir() / "materials.toml").read_text()
    bad = tmp_path / "m.toml"
    bad.write_text(text.replace("half_width_mm = [4.0, 3.3, 1.4]", "half_width_mm = [4.0, 3.3]"))
    with pytest.raises(DataFileError, match="half_width_mm"):
        load_paint(str(bad))
    bad.write_text(text.replace("[mouth_cavity]", "[mouth]"))
    with pytest.raises(DataFileError, match="mouth_cavity"):
        load_paint(str(bad))


def test_draft_frames_match_antialiased_ones(mesh):
    """Without multisampling only silhouette pixels differ."""
    smooth = render_face(mesh.vertices, "front", 256).color.astype(int)
    draft = render_face(mesh.vertices, "front", 256, antialias=False).color.astype(int)
    diff = np.abs(smooth - draft).max(axis=2)
    assert (diff > 0).any()  # the edges really changed
    assert (diff > 40).mean() < 0.02 and np.abs(smooth - draft).mean() < 1.5


@pytest.mark.slow
def test_pupils_are_dark_on_every_face(studio):
    # Regression: on about one face in four the eye-socket skin behind the
    # eyeball showed skin-coloured through the pupil opening.
    ids = studio.feature_points.ids
    pupils = [ids.index("3.5"), ids.index("3.6")]
    for face in studio.random_faces(40, seed=11, sigma=3.0):
        r = studio.renderer.render(face.vertices, "front", 512)
        px, _ = r.project(studio.feature_points.positions(face.vertices)[pupils])
        for x, y in np.round(px).astype(int):
            assert r.color[y - 1:y + 2, x - 1:x + 2].mean() < 60, face.name


def test_a_dropped_renderer_does_not_break_the_others(mesh, fdps):
    # pyrender's EGL clean-up terminates the shared display: a renderer that is
    # garbage-collected (a Studio dropped by a cache) must not take the others' contexts.
    import gc

    from studio.render.renderer import FaceRenderer

    keep = FaceRenderer(mesh, fdps)
    before = keep.render(mesh.vertices, "front", 96).color
    dropped = FaceRenderer(mesh, fdps)
    dropped.render(mesh.vertices, "front", 96)
    del dropped
    gc.collect()
    np.testing.assert_array_equal(keep.render(mesh.vertices, "front", 96).color, before)
