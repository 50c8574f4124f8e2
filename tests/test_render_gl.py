"""The GL layer (studio/render/gl.py): depth in millimetres, multisampled edges,
requests checked, bounded framebuffers, and the same bytes from pyrender's context.

A :class:`~studio.render.gl.Server` must stay on the thread that made its
context, so each test here runs its server on one worker thread."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from studio.base.errors import StudioError
from studio.render import gl

pytestmark = pytest.mark.render

ROOT = Path(__file__).resolve().parents[1]
NEAR, FAR = 50.0, 500.0


@pytest.fixture(scope="module")
def server():
    with ThreadPoolExecutor(1) as pool:
        s = gl.Server()
        yield lambda method, *args: pool.submit(s.call, method, args).result()


def _camera(**changes) -> gl.Camera:
    values = dict(view_projection=gl.perspective(np.radians(40.0), NEAR, FAR), eye=np.zeros(3),
                  towards_light=np.tile([0.0, 0.0, 1.0], (gl.LIGHT_COUNT, 1)),
                  radiance=np.full((gl.LIGHT_COUNT, 3), 0.5), ambient=np.full(3, 0.1),
                  background=(0.2, 0.3, 0.4), near=NEAR, far=FAR)
    values.update(changes)
    return gl.Camera(**values)


def _square(z: float, half: float = 20.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square facing the camera (looking down -z) at depth ``-z``: indices, static, moving."""
    corners = np.array([[-half, -half, -z], [half, -half, -z], [half, half, -z], [-half, half, -z]])
    moving = np.hstack([corners, np.tile([0.0, 0.0, 1.0], (4, 1))]).astype(np.float32)
    static = np.tile([0.8, 0.5, 0.3, 1.0, 0.6, 0.0], (4, 1)).astype(np.float32)
    return np.array([0, 1, 2, 0, 2, 3], dtype=np.uint32), static, moving


def test_depth_is_the_distance_along_the_view_axis(server):
    indices, static, moving = _square(200.0)
    server("upload", 1, indices, static)
    color, depth = server("draw", 1, moving, _camera(), 64, gl.SAMPLES, True)
    assert color.shape == (64, 64, 3) and color.dtype == np.uint8
    assert depth.shape == (64, 64) and depth.dtype == np.float32
    # the square fills the middle: 200 mm away (24-bit depth: well under 0.1 mm here)
    assert abs(float(depth[32, 32]) - 200.0) < 0.1
    # the corners see the background: depth 0, the clear colour (sRGB)
    assert depth[0, 0] == 0.0 and tuple(color[0, 0]) == tuple(round(c * 255) for c in (0.2, 0.3, 0.4))
    # the square is lit and not background-coloured
    assert color[32, 32, 0] > color[32, 32, 2] + 40
    # no depth asked for: none read back
    assert server("draw", 1, moving, _camera(), 64, 0, False)[1] is None


def test_multisampling_softens_edges_only(server):
    indices, static, moving = _square(200.0)
    tilted = moving.copy()
    tilted[:, 0] += tilted[:, 1] * 0.3  # slanted sides: a jagged edge without multisampling
    server("upload", 2, indices, static)
    smooth, _ = server("draw", 2, tilted, _camera(), 96, gl.SAMPLES, False)
    sharp, _ = server("draw", 2, tilted, _camera(), 96, 0, False)
    inside = (smooth == sharp).all(axis=2)
    assert inside[48, 48] and inside.mean() > 0.9
    # pixels on the edges take in-between colours with 4 samples, not without
    colours = lambda im: {tuple(p) for p in im.reshape(-1, 3)}  # noqa: E731
    assert len(colours(sharp)) <= 3 < len(colours(smooth))


def test_bad_requests_are_one_line_errors(server):
    indices, static, moving = _square(100.0)
    server("upload", 3, indices, static)
    cases = [
        (("paint", 3), "no call 'paint'"),
        (("draw", 99, moving, _camera(), 32, 0, False), "no mesh 99"),
        (("draw", 3, moving[:3], _camera(), 32, 0, False), "moving must have 4 rows"),
        (("draw", 3, moving[:, :3], _camera(), 32, 0, False), r"moving must have shape \(n, 6\)"),
        (("upload", 4, indices + 4, static), "indices point past"),
        (("upload", 4, indices, static[:, :4]), r"static must have shape \(n, 6\)"),
    ]
    for request, message in cases:
        with pytest.raises(StudioError, match=message):
            server(*request)
    server("free", 3)
    with pytest.raises(StudioError, match="no mesh 3"):
        server("draw", 3, moving, _camera(), 32, 0, False)
    server("free", 3)  # freeing twice is harmless
    with pytest.raises(StudioError, match="platform must be"):
        gl.make_context("vulkan")


def test_framebuffers_are_kept_for_a_few_sizes_only(server):
    indices, static, moving = _square(150.0)
    server("upload", 5, indices, static)
    first = server("draw", 5, moving, _camera(), 40, 0, False)[0]
    for size in range(41, 41 + 2 * gl.KEPT_TARGETS):
        assert server("draw", 5, moving, _camera(), size, size % 2 * gl.SAMPLES, False)[0].shape == (size, size, 3)
    # the first size's framebuffer was freed and is made again: the same picture
    assert np.array_equal(server("draw", 5, moving, _camera(), 40, 0, False)[0], first)


@pytest.mark.slow
def test_pyrenders_context_draws_the_same_bytes():
    """Other platforms (OSMesa, a display) get their context from pyrender; the
    drawing is the studio's either way, so on EGL the two contexts agree."""
    code = """
import numpy as np
from studio.render import gl
from studio.render.renderer import FaceRenderer, _camera, VIEWS
r = FaceRenderer()
gather, static, indices = r._arrays((None, None, 1.0, None), None)
moving = r._moving(r._mesh.vertices, gather)
pictures = []
for platform in ("egl", "pyrender"):
    s = gl.Server(platform)
    s.upload(1, indices, static)
    pictures.append(s.draw(1, moving, _camera(VIEWS["three_quarter"])[0], 128, gl.SAMPLES, True))
(c1, d1), (c2, d2) = pictures
print(np.array_equal(c1, c2), np.array_equal(d1, d2), int((d1 > 0).sum()))
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    same_color, same_depth, drawn = proc.stdout.split()
    assert same_color == "True" and same_depth == "True" and int(drawn) > 128 * 128 // 5
