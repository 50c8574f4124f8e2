"""Mesh export: OBJ + MTL, GLB, PLY."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from studio.formats.mesh_export import GLB_SCALE, write_glb, write_obj, write_ply


@pytest.fixture(scope="module")
def face_vertices(calibrator, random_sets):
    return calibrator.calibrate(random_sets[3]).vertices


def test_obj_keeps_vertex_order_quads_and_materials(tmp_path, face_vertices, mesh):
    obj, mtl = write_obj(tmp_path / "f.obj", face_vertices, mesh)
    text = obj.read_text()
    v = np.array([line.split()[1:] for line in text.splitlines() if line.startswith("v ")], dtype=float)
    np.testing.assert_allclose(v, face_vertices, atol=6e-5)
    faces = [line for line in text.splitlines() if line.startswith("f ")]
    assert len(faces) == len(mesh.faces)
    assert sum(len(f.split()) == 5 for f in faces) == int((mesh.faces[:, 3] >= 0).sum())
    for name in mesh.materials:
        assert f"usemtl {name}" in text and f"newmtl {name}" in mtl.read_text()
    scene = trimesh.load(obj, process=False)
    assert len(scene.geometry) == len(mesh.materials)


def test_glb_is_in_metres_with_every_material(tmp_path, face_vertices, mesh):
    path = write_glb(tmp_path / "f.glb", face_vertices, mesh)
    scene = trimesh.load(path, process=False)
    assert set(scene.geometry) == set(mesh.materials)
    extent = np.ptp(scene.to_geometry().vertices, axis=0)
    np.testing.assert_allclose(extent, np.ptp(face_vertices, axis=0) * GLB_SCALE, rtol=1e-3)


def test_ply_keeps_vertex_order(tmp_path, face_vertices, mesh):
    path = write_ply(tmp_path / "f.ply", face_vertices, mesh)
    m = trimesh.load(path, process=False)
    np.testing.assert_allclose(m.vertices, face_vertices, atol=1e-3)
    assert len(m.faces) == len(mesh.triangles)
    assert m.visual.vertex_colors.shape == (mesh.n_vertices, 4)


def test_exports_are_deterministic(tmp_path, face_vertices, mesh):
    for writer, name in ((write_glb, "g.glb"), (write_ply, "p.ply")):
        a = writer(tmp_path / f"a{name}", face_vertices, mesh).read_bytes()
        b = writer(tmp_path / f"b{name}", face_vertices.copy(), mesh).read_bytes()
        assert a == b
    a = write_obj(tmp_path / "a.obj", face_vertices, mesh)[0].read_text()
    b = write_obj(tmp_path / "b.obj", face_vertices.copy(), mesh)[0].read_text().replace("b.mtl", "a.mtl")
    assert a == b
