"""Mesh export: OBJ + MTL, GLB, PLY."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import trimesh

from studio.formats.glb import GLB_SCALE, write_glb
from studio.formats.mesh_export import write_obj, write_ply


@pytest.fixture(scope="module")
def face_vertices(calibrator, random_sets):
    return calibrator.calibrate(random_sets[3]).vertices


def test_obj_keeps_vertex_order_quads_and_materials(tmp_path, face_vertices, mesh):
    obj, mtl, *_maps = write_obj(tmp_path / "f.obj", face_vertices, mesh)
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
    # smooth vertex normals: one per vertex, vertex k's is vn k in every face corner
    from studio.generic.mesh import vertex_normals

    vn = np.array([line.split()[1:] for line in text.splitlines() if line.startswith("vn ")], dtype=float)
    np.testing.assert_allclose(vn, vertex_normals(face_vertices, mesh.triangles, mesh.n_vertices), atol=6e-6)
    corners = [c.split("/") for f in faces[:500] + faces[-500:] for c in f.split()[1:]]
    assert all(len(c) == 3 and c[0] == c[2] for c in corners)


def test_obj_carries_the_skins_base_colour_maps(tmp_path, face_vertices, mesh):
    from PIL import Image

    from studio.generic.painting import painted_texture

    written = write_obj(tmp_path / "f.obj", face_vertices, mesh)
    assert sorted(p.name for p in written) == ["f.mtl", "f.obj", "f_head.png", "f_skin.png"]
    mtl = (tmp_path / "f.mtl").read_text()
    assert "map_Kd f_skin.png" in mtl and "map_Kd f_head.png" in mtl
    for name, material in (("f_skin.png", "M_Face"), ("f_head.png", "M_BackHead")):
        assert np.array_equal(np.asarray(Image.open(tmp_path / name)), painted_texture(mesh, None, material))
    # the mapped materials' uvs within their own images (the ICT layout's tiles along u brought to 0..1)
    vt = np.array([line.split()[1:] for line in (tmp_path / "f.obj").read_text().splitlines()
                   if line.startswith("vt ")], dtype=float)
    for material in ("M_Face", "M_BackHead"):
        used = mesh.face_uvs[mesh.face_material == mesh.material_index(material)]
        used = np.unique(used[used >= 0])
        assert vt[used].min() >= 0.0 and vt[used].max() <= 1.0, material


def test_glb_is_in_metres_with_every_rendered_material(tmp_path, face_vertices, mesh):
    from studio.generic.appearance import load_materials

    path = write_glb(tmp_path / "f.glb", face_vertices, mesh)
    scene = trimesh.load(path, process=False)
    styles, _ = load_materials()
    hidden = {name for name in mesh.materials if not styles[name].render}
    # the layers the studio's renders leave out (the clear eyeball shells, tear film, occlusion
    # shadow, lash cards) are left out of the engine export too, and named in it: without their
    # alpha maps a viewer draws them as dark sheets around the eyes
    assert hidden == {"M_ScleraLeft", "M_ScleraRight", "M_LacrimalFluid", "M_EyeBlend", "M_EyeOcclusion",
                      "M_EyeLashes"}
    assert set(scene.geometry) == set(mesh.materials) - hidden
    doc, _ = _glb_document(path.read_bytes())
    assert set(doc["asset"]["extras"]["leftOut"]) == hidden and "metres" in doc["asset"]["extras"]["units"]
    extent = np.ptp(scene.to_geometry().vertices, axis=0)
    np.testing.assert_allclose(extent, np.ptp(face_vertices, axis=0) * GLB_SCALE, rtol=1e-3)


def _glb_document(data: bytes) -> tuple[dict, bytes]:
    n = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + n])
    return doc, data[20 + n + 8:]


def _floats(doc, blob, k) -> np.ndarray:
    acc = doc["accessors"][k]
    view = doc["bufferViews"][acc["bufferView"]]
    width = {"VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    return np.frombuffer(blob, np.float32, acc["count"] * width, view["byteOffset"]).reshape(-1, width)


def test_glb_has_smooth_normals_uvs_and_colours(face_vertices, mesh):
    from studio.formats.glb import glb_bytes
    from studio.generic.mesh import vertex_normals

    doc, blob = _glb_document(glb_bytes(face_vertices, mesh))
    from studio.generic.appearance import load_materials

    styles, _ = load_materials()
    assert [n["name"] for n in doc["nodes"]] == [m["name"] for m in doc["meshes"]] == [
        name for k, name in enumerate(mesh.materials) if (mesh.triangle_material == k).any() and styles[name].render]
    want = vertex_normals(face_vertices, mesh.triangles, mesh.n_vertices)
    skin = doc["meshes"][[m["name"] for m in doc["meshes"]].index("M_Face")]["primitives"][0]
    attrs = skin["attributes"]
    assert set(attrs) == {"POSITION", "NORMAL", "TEXCOORD_0"}
    # the skin's colours, brows included, are a base-colour map over a white factor
    pbr = doc["materials"][skin["material"]]["pbrMetallicRoughness"]
    assert pbr["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0] and pbr["baseColorTexture"]["texCoord"] == 0
    assert len(doc["images"]) == 2 and all(i["mimeType"] == "image/png" for i in doc["images"])
    eyes = [m["primitives"][0]["attributes"] for m in doc["meshes"] if styles[m["name"]].eye]
    assert eyes and all(set(a) == {"POSITION", "NORMAL", "COLOR_0"} for a in eyes)
    pos, normals = _floats(doc, blob, attrs["POSITION"]), _floats(doc, blob, attrs["NORMAL"])
    # each glTF vertex is a generic vertex (split on uv seams): its normal is that vertex's smooth normal
    sel = mesh.triangle_material == mesh.material_index("M_Face")
    pairs = np.unique(np.stack([mesh.triangles[sel].ravel(), mesh.triangle_uvs[sel].ravel()], axis=1), axis=0)
    np.testing.assert_allclose(pos, face_vertices[pairs[:, 0]] * GLB_SCALE, atol=1e-6)
    np.testing.assert_allclose(normals, want[pairs[:, 0]], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    # normals point out of the face: the nose tip's is along +z
    tip = np.argmax(pos[:, 2])
    assert normals[tip, 2] > 0.9
    uv = _floats(doc, blob, attrs["TEXCOORD_0"])
    np.testing.assert_allclose(uv[:, 0], mesh.uvs[pairs[:, 1], 0], atol=1e-7)
    np.testing.assert_allclose(uv[:, 1], 1.0 - mesh.uvs[pairs[:, 1], 1], atol=1e-7)


def test_glb_textured_skin_and_validator(tmp_path, face_vertices, mesh):
    from studio.formats.glb import glb_bytes
    from test_blendshapes import HAVE_VALIDATOR, VALIDATOR

    texture = np.random.default_rng(7).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    textured = glb_bytes(face_vertices, mesh, texture=texture)
    doc, _ = _glb_document(textured)
    skin = doc["meshes"][[m["name"] for m in doc["meshes"]].index("M_Face")]
    assert doc["images"][0]["mimeType"] == "image/png"
    assert doc["materials"][skin["primitives"][0]["material"]]["pbrMetallicRoughness"]["baseColorTexture"] == {
        "index": 0, "texCoord": 0}
    if not HAVE_VALIDATOR:
        pytest.skip("node / tools/node_modules/gltf-validator missing")
    files = [tmp_path / "plain.glb", tmp_path / "textured.glb"]
    files[0].write_bytes(glb_bytes(face_vertices, mesh))
    files[1].write_bytes(textured)
    done = subprocess.run(["node", str(VALIDATOR), *map(str, files)], capture_output=True, text=True, timeout=300)
    reports = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(reports) == 2 and done.returncode == 0, done.stdout + done.stderr
    for r in reports:
        assert r["errors"] == 0 and r["warnings"] == 0, r["messages"]


def test_the_painted_colours_are_baked_into_the_skin_maps(mesh):
    from studio.generic.painting import SKIN_MATERIALS, appearance_colors, painted_texture
    from studio.generic.uv_layout import uv_tile

    colors = appearance_colors(mesh)
    assert [uv_tile(mesh, name) for name in SKIN_MATERIALS] == [0, 1]  # each material its own tile along u
    for name in SKIN_MATERIALS:
        tex = painted_texture(mesh, None, name)
        size = tex.shape[0]
        assert tex.shape == (size, size, 3) and tex.dtype == np.uint8 and not tex.flags.writeable
        # the texel under each vertex's uv (in the material's own tile) has the vertex's colour
        sel = mesh.triangle_material == mesh.material_index(name)
        uv = mesh.uvs[mesh.triangle_uvs[sel].ravel()].copy()
        uv[:, 0] -= uv_tile(mesh, name)
        col = np.clip((uv[:, 0] * size).astype(int), 0, size - 1)
        row = np.clip(((1.0 - uv[:, 1]) * size).astype(int), 0, size - 1)
        error = np.abs(tex[row, col] / 255.0 - colors[mesh.triangles[sel].ravel()]).max(axis=1)
        assert np.median(error) < 0.01 and np.percentile(error, 95) < 0.05, name
        assert np.ptp(tex.reshape(-1, 3), axis=0).max() > 100  # brows, cavities: not one flat colour
    # a look changes the map; the same look gives the same (cached) map
    from studio.generic.appearance import Appearance

    dark = painted_texture(mesh, Appearance(skin_color=(0.3, 0.2, 0.15)), "M_Face")
    assert dark.mean() < painted_texture(mesh, None, "M_Face").mean() - 40
    assert painted_texture(mesh, Appearance(skin_color=(0.3, 0.2, 0.15)), "M_Face") is dark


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
