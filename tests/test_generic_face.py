"""The vendored ICT generic face."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from studio.generic.mesh import ARCHIVE_NAME, archive_path, archive_sha256
from studio.base.paths import generic_face_dir


def test_archive_is_byte_identical_to_the_recorded_source():
    provenance = (generic_face_dir() / "PROVENANCE.md").read_text()
    recorded = re.search(r"`([0-9a-f]{64})`", provenance).group(1)
    assert archive_sha256() == recorded


def test_licence_travels_with_the_data():
    text = (generic_face_dir() / "LICENSE.ICT").read_text()
    assert "MIT License" in text and "USC Institute for Creative Technologies" in text


def test_mesh_is_the_whole_head_in_millimetres(mesh):
    raw = np.load(archive_path())
    assert mesh.n_vertices == 26719 and mesh.n_modes == 100
    np.testing.assert_allclose(mesh.vertices, raw["vertices"].astype(np.float64) * 10.0)
    for group in ("face", "head_and_neck", "mouth_socket", "teeth", "gums_and_tongue",
                  "eyeball_left", "eyeball_right", "eyelashes_left", "eyelashes_right"):
        assert mesh.group_slice(group).stop > mesh.group_slice(group).start
    # a head is about 25 cm from ear to ear and 30 cm from neck to top
    extent = np.ptp(mesh.vertices, axis=0)
    assert 220 < extent[0] < 270 and 300 < extent[1] < 360


def test_triangulation_covers_every_polygon(mesh):
    quads = int((mesh.faces[:, 3] >= 0).sum())
    assert len(mesh.triangles) == len(mesh.faces) + quads
    assert set(np.unique(mesh.triangle_polygon)) == set(range(len(mesh.faces)))
    assert mesh.triangles.min() >= 0 and mesh.triangles.max() < mesh.n_vertices


def test_identity_vertices_zero_weights_give_the_generic_face(mesh):
    np.testing.assert_allclose(mesh.identity_vertices(np.zeros(mesh.n_modes)), mesh.vertices, atol=1e-9)


def test_archive_name_is_vendored():
    assert (Path(generic_face_dir()) / ARCHIVE_NAME).is_file()
