"""Export of calibrated faces: OBJ + MTL, GLB (glTF 2.0) and PLY.

All formats keep the whole head (skin, mouth socket, teeth, gums and tongue,
eyeballs, eyelashes and ICT's overlay layers), each ICT material as its own
group. OBJ and PLY keep the generic face's vertex order (so every studio face
is in correspondence with every other) and are in millimetres; GLB follows
the glTF convention of metres. Output is deterministic: the same face gives
the same bytes.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..generic.mesh import GenericMesh, load_generic_mesh
from ..generic.appearance import Appearance, load_materials, srgb_to_linear
from ..generic.painting import SKIN_MATERIALS, TEXTURED_MATERIAL, appearance_colors
from ..base.atomic import write_bytes_atomic

#: glTF's unit is the metre.
GLB_SCALE = 1e-3



def _fmt_rows(prefix: str, values: np.ndarray, fmt: str) -> str:
    if not len(values):
        return ""
    cols = values.shape[1]
    line = prefix + " " + " ".join([fmt] * cols) + "\n"
    return (line * len(values)) % tuple(values.ravel().tolist())


def _clean(values: np.ndarray, decimals: int) -> np.ndarray:
    # Round, and turn -0.0 into 0.0 so identical faces give identical bytes.
    out = np.round(np.asarray(values, dtype=np.float64), decimals)
    out[out == 0] = 0.0
    return out


def obj_text(vertices: np.ndarray, mesh: GenericMesh, mtl_name: str) -> str:
    """Wavefront OBJ text (quads kept, UVs, one group per material)."""
    out = io.StringIO()
    out.write("# Face Studio calibrated face (generic-face topology: ICT Face Model Light)\n")
    out.write("# units: millimetres; +x the subject's left, +y up, +z out of the face\n")
    out.write(f"mtllib {mtl_name}\n")
    out.write(_fmt_rows("v", _clean(vertices, 4), "%.4f"))
    out.write(_fmt_rows("vt", _clean(mesh.uvs, 6), "%.6f"))
    faces, fuv, fmat = mesh.faces + 1, mesh.face_uvs + 1, mesh.face_material
    for k, name in enumerate(mesh.materials):
        sel = fmat == k
        if not sel.any():
            continue
        out.write(f"g {name}\nusemtl {name}\ns 1\n")
        for quad in (True, False):
            part = sel & ((mesh.faces[:, 3] >= 0) == quad)
            n = 4 if quad else 3
            if not part.any():
                continue
            pairs = np.stack([faces[part][:, :n], fuv[part][:, :n]], axis=2).reshape(-1, 2 * n)
            line = "f " + " ".join(["%d/%d"] * n) + "\n"
            out.write((line * len(pairs)) % tuple(pairs.ravel().tolist()))
    return out.getvalue()


def _skin_color(name: str, style, appearance: Appearance | None):
    if appearance is not None and appearance.skin_color is not None and name in SKIN_MATERIALS:
        return tuple(appearance.skin_color)
    return style.color


def mtl_text(appearance: Appearance | None = None, skin_texture: str | None = None) -> str:
    """MTL text with one entry per ICT material (colours sRGB; the skin's from the
    appearance; ``skin_texture``: an image file for the face skin, ``map_Kd``)."""
    styles, _ = load_materials()
    lines = ["# Face Studio materials (sRGB colours; see generic_face/materials.toml)"]
    for name, s in styles.items():
        shininess = (1.0 - s.roughness) ** 2 * 900 + 10
        textured = skin_texture is not None and name == TEXTURED_MATERIAL
        kd = (1.0, 1.0, 1.0) if textured else _skin_color(name, s, appearance)
        lines += [f"newmtl {name}", "Ka 0 0 0", "Kd %.4f %.4f %.4f" % kd, "Ks 0.04 0.04 0.04",
                  f"Ns {shininess:.1f}", f"d {s.alpha:.3f}", "illum 2"]
        lines += [f"map_Kd {skin_texture}", ""] if textured else [""]
    return "\n".join(lines)


def png_bytes(texture: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(texture, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def obj_files(stem: str, vertices: np.ndarray, mesh: GenericMesh | None = None,
              appearance: Appearance | None = None, texture: np.ndarray | None = None) -> dict[str, bytes]:
    """The OBJ's files by name: ``<stem>.obj``, ``<stem>.mtl`` and, with a skin
    texture, ``<stem>_skin.png`` (which the MTL refers to)."""
    mesh = mesh or load_generic_mesh()
    skin = f"{stem}_skin.png" if texture is not None else None
    files = {f"{stem}.obj": obj_text(vertices, mesh, f"{stem}.mtl").encode("utf-8"),
             f"{stem}.mtl": mtl_text(appearance, skin).encode("utf-8")}
    if skin:
        files[skin] = png_bytes(texture)
    return files


def write_obj(path: str | Path, vertices: np.ndarray, mesh: GenericMesh | None = None,
              appearance: Appearance | None = None, texture: np.ndarray | None = None) -> list[Path]:
    """Write ``path`` (.obj) and its ``.mtl`` beside it, atomically (and
    ``<stem>_skin.png`` with a skin texture)."""
    path = Path(path)
    return [write_bytes_atomic(path.with_name(name), data)
            for name, data in obj_files(path.stem, vertices, mesh, appearance, texture).items()]




_PARTS: dict[int, tuple] = {}


def _material_parts(mesh: GenericMesh) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Per ICT material with triangles: its name, its (vertex, uv) pairs (n, 2)
    and its triangles over them (m, 3). glTF vertices carry one uv, so vertices
    are split on uv seams. Topology only: computed once per mesh."""
    cached = _PARTS.get(id(mesh))
    if cached is not None and cached[0] is mesh:
        return cached[1]
    parts = []
    tris, tmat = mesh.triangles, mesh.triangle_material
    uv_tris = mesh.triangle_uvs  # per-corner uv index, in mesh.triangles' order
    for k, name in enumerate(mesh.materials):
        sel = tmat == k
        if not sel.any():
            continue
        pairs = np.stack([tris[sel].ravel(), uv_tris[sel].ravel()], axis=1)
        uniq, inverse = np.unique(pairs, axis=0, return_inverse=True)
        parts.append((name, uniq, inverse.reshape(-1, 3)))
    _PARTS[id(mesh)] = (mesh, parts)
    return parts


def glb_bytes(vertices: np.ndarray, mesh: GenericMesh | None = None, appearance: Appearance | None = None,
              texture: np.ndarray | None = None) -> bytes:
    """glTF 2.0 binary of the face, one mesh per ICT material (metres); with
    ``texture`` (S, S, 3) uint8, the face skin's base colour is that image."""
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    mesh = mesh or load_generic_mesh()
    styles, _ = load_materials()
    colors = appearance_colors(mesh, appearance)
    scene = trimesh.Scene()
    for name, uniq, local_faces in _material_parts(mesh):
        style = styles.get(name)
        positions = vertices[uniq[:, 0]] * GLB_SCALE
        if style is not None and style.eye:
            # glTF vertex colours and colour factors are linear light
            rgba = np.c_[srgb_to_linear(colors[uniq[:, 0]]), np.ones(len(uniq))]
            part = trimesh.Trimesh(positions, local_faces, vertex_colors=(rgba * 255).round().astype(np.uint8),
                                   process=False)
        else:
            color = tuple(srgb_to_linear(_skin_color(name, style, appearance))) if style else (1.0, 1.0, 1.0)
            alpha = style.alpha if style else 1.0
            image = None
            if texture is not None and name == TEXTURED_MATERIAL:
                from PIL import Image

                image, color = Image.fromarray(np.asarray(texture, dtype=np.uint8)), (1.0, 1.0, 1.0)
            material = PBRMaterial(name=name, baseColorFactor=[*color, alpha], baseColorTexture=image,
                                   metallicFactor=style.metallic if style else 0.0,
                                   roughnessFactor=style.roughness if style else 0.5,
                                   alphaMode="BLEND" if alpha < 1 else "OPAQUE", doubleSided=alpha < 1)
            part = trimesh.Trimesh(positions, local_faces,
                                   visual=TextureVisuals(uv=mesh.uvs[uniq[:, 1]], material=material),
                                   process=False)
        scene.add_geometry(part, node_name=name, geom_name=name)
    return scene.export(file_type="glb")


def write_glb(path: str | Path, vertices: np.ndarray, mesh: GenericMesh | None = None,
              appearance: Appearance | None = None, texture: np.ndarray | None = None) -> Path:
    """Write a GLB atomically."""
    return write_bytes_atomic(path, glb_bytes(vertices, mesh, appearance, texture))


def ply_bytes(vertices: np.ndarray, mesh: GenericMesh | None = None, appearance: Appearance | None = None) -> bytes:
    """Binary PLY: all vertices in generic order, triangles, sRGB vertex colours."""
    mesh = mesh or load_generic_mesh()
    colors = (appearance_colors(mesh, appearance) * 255).round().astype(np.uint8)
    v = _clean(vertices, 4).astype(np.float32)
    t = mesh.triangles.astype(np.int32)
    header = "\n".join([
        "ply", "format binary_little_endian 1.0",
        "comment Face Studio calibrated face; millimetres; +x subject's left, +y up, +z out of the face",
        f"element vertex {len(v)}", "property float x", "property float y", "property float z",
        "property uchar red", "property uchar green", "property uchar blue",
        f"element face {len(t)}", "property list uchar int vertex_indices", "end_header", ""]).encode("ascii")
    vert_dtype = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    vert = np.empty(len(v), dtype=vert_dtype)
    vert["p"], vert["c"] = v, colors
    face_dtype = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    face = np.empty(len(t), dtype=face_dtype)
    face["n"], face["i"] = 3, t
    return header + vert.tobytes() + face.tobytes()


def write_ply(path: str | Path, vertices: np.ndarray, mesh: GenericMesh | None = None,
              appearance: Appearance | None = None) -> Path:
    """Write a PLY atomically."""
    return write_bytes_atomic(path, ply_bytes(vertices, mesh, appearance))
