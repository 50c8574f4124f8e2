"""Fast frame sequences: the still renderer's draft pixels, to the byte, in order."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from studio.base.errors import StudioError
from studio.render.renderer import default_renderer


@pytest.fixture(scope="module")
def posed(studio):
    face = studio.random_faces(1, seed=4, sigma=2.0)[0]
    an = face.animator
    return face, [face.vertices, an.expression("joy", 50), an.viseme("A:"), an.expression("surprise", 63)]


def _same(a, b):
    """The same pixels: one GL server draws clip frames and stills."""
    return a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("view, size", [("front", 128), ("three_quarter", 160), ("profile", 96)])
def test_sequence_frames_match_the_still_renderer(posed, view, size):
    face, poses = posed
    with face.frame_sequence(view, size) as seq:
        frames = list(seq.frames(iter(poses)))
    assert len(frames) == len(poses)
    for v, frame in zip(poses, frames):
        still = face.render_vertices(v, view, size, antialias=False)
        assert frame.shape == (size, size, 3) and frame.dtype == np.uint8
        assert _same(frame, still)
    # the poses differ, so the frames do: nothing was drawn from a stale buffer
    assert np.abs(frames[0].astype(int) - frames[2].astype(int)).max() > 40


@pytest.mark.slow
def test_sequence_with_vertex_colours(posed, mesh):
    face, poses = posed
    colors = np.tile([0.2, 0.6, 0.3], (mesh.n_vertices, 1))
    r = default_renderer()
    with r.sequence("front", 96, colors=colors) as seq:
        frame = seq.render(poses[1])
    still = r.render(poses[1], "front", 96, colors=colors, antialias=False).color
    assert _same(frame, still)
    # the green skin shows
    assert frame[48, 48, 1] > frame[48, 48, 0]


@pytest.mark.slow
def test_sequences_from_another_thread_and_after_closing(posed):
    face, poses = posed
    out = {}

    def job():
        with face.frame_sequence("front", 64) as seq:
            out["frame"] = seq.render(poses[0])

    t = threading.Thread(target=job)
    t.start()
    t.join()
    assert out["frame"].shape == (64, 64, 3)
    seq = face.frame_sequence("front", 64)
    seq.close()
    with pytest.raises(StudioError, match="closed"):
        seq.render(poses[0])


@pytest.mark.parametrize("kwargs, message", [
    (dict(view="top"), "view must be one of"),
    (dict(size=8), "size must be a whole number of pixels from 16"),
    (dict(brow_thickness=9), "brow_thickness"),
])
def test_bad_sequence_arguments(kwargs, message):
    with pytest.raises(StudioError, match=message):
        default_renderer().sequence(**kwargs)


@pytest.mark.slow
def test_bad_sequence_vertices(posed, mesh):
    face, poses = posed
    with face.frame_sequence("front", 64) as seq:
        with pytest.raises(StudioError, match="vertices must have shape"):
            seq.render(np.zeros((10, 3)))
        bad = poses[0].copy()
        bad[5, 1] = np.nan
        with pytest.raises(StudioError, match="vertices contain NaN"):
            seq.render(bad)
