"""glTF 2.0 (GLB) with morph targets: animated clips and blendshape rigs.

The rig's muscle deformation is linear, so each actuator is one morph target
and a frame's muscle activations are exactly its target weights. The joints
are not linear: the jaw, the eyelids and the eyes are sampled at a few
values each and blended piecewise-linearly (exact at the samples). Head
rotation animates the head node. A blendshape rig is the neutral face with
named targets and no animation. Every primitive has smooth vertex normals,
and every target its change of them. Targets are stored sparse (only the
vertices they move), in metres like every glTF.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from ..base.atomic import write_bytes_atomic
from ..generic.painting import appearance_colors, base_color_maps
from .glb import (FLOAT, UINT, GLB_SCALE, GLBBuilder, GLBImages, asset, glb_container, left_out,
                  material_parts, skin_uvs)
from ..generic.appearance import load_materials, srgb_to_linear
from ..generic.mesh import vertex_normals
from ..animation.rig import RigState

JAW_SAMPLES = (0.15, 0.3, 0.45, 0.6)  # rad
LID_SAMPLES = (-0.5, 0.5, 1.0)  # closure
EYE_SAMPLES = (-0.4, 0.4)  # rad
#: A target's normal changes below this (unit normals, about 0.06°) are left out
#: of its sparse rows: they shade the same. The normal targets still make the
#: blendshape GLB 1.6 times larger (15.6 -> 24.4 MB; at 2e-4, 26.3 MB), since a
#: shape turns the normals wherever it moves the skin.
GLTF_NORMAL_DELTA_MIN = 1e-3


def _tent(value: float, samples: tuple[float, ...]) -> np.ndarray:
    """Weights of the samples whose blend is piecewise-linear in ``value``.

    The knots are the samples and 0 (the rest pose, no target); outside them
    the first or last segment is extended.
    """
    knots = np.array(sorted(set(samples) | {0.0}))
    j = int(np.clip(np.searchsorted(knots, value) - 1, 0, len(knots) - 2))
    t = (value - knots[j]) / (knots[j + 1] - knots[j])
    w = np.zeros(len(knots))
    w[j], w[j + 1] = 1.0 - t, t
    return np.array([w[np.flatnonzero(knots == s)[0]] for s in samples])


def target_fields(animator) -> tuple[list[str], np.ndarray]:
    """Names and (K, V, 3) displacements (mm) of every morph target."""
    rig = animator.rig
    rest = rig.rest
    names = list(rig.muscle_names)
    fields = [rig.basis[k].astype(np.float64) for k in range(len(names))]

    def joint(**kw):
        st = rig.neutral()
        for key, value in kw.items():
            setattr(st, key, value)
        return rig.deform(st) - rest

    for a in JAW_SAMPLES:
        names.append(f"jaw_open_{a:g}")
        fields.append(joint(jaw_open=a))
    names += ["jaw_thrust_1mm", "jaw_shift_1mm"]
    fields += [joint(jaw_thrust=1.0), joint(jaw_shift=1.0)]
    for lid, label in enumerate(("upper_left", "upper_right", "lower_left", "lower_right")):
        for c in LID_SAMPLES:
            closure = np.zeros(4)
            closure[lid] = c
            names.append(f"lid_{label}_{c:g}")
            fields.append(joint(lid_close=closure))
    for eye, label in enumerate(("left", "right")):
        for axis in ("yaw", "pitch"):
            for a in EYE_SAMPLES:
                value = np.zeros(2)
                value[eye] = a
                names.append(f"eye_{label}_{axis}_{a:g}")
                fields.append(joint(**{f"eye_{axis}": value}))
    return names, np.stack(fields)


def state_weights(state: RigState, n_actuators: int) -> np.ndarray:
    """Morph-target weights of a rig state (same order as :func:`target_fields`)."""
    w = [np.asarray(state.contractions, dtype=float)[:n_actuators]]
    w.append(_tent(state.jaw_open, JAW_SAMPLES))
    w.append(np.array([state.jaw_thrust, state.jaw_shift]))
    for lid in range(4):
        w.append(_tent(float(state.lid_close[lid]), LID_SAMPLES))
    for eye in range(2):
        w.append(_tent(float(state.eye_yaw[eye]), EYE_SAMPLES))
        w.append(_tent(float(state.eye_pitch[eye]), EYE_SAMPLES))
    return np.concatenate(w)


def _quat(state: RigState) -> np.ndarray:
    """Head rotation (pitch about x, then yaw about y, then roll about z) as x, y, z, w."""
    from scipy.spatial.transform import Rotation

    p, y, r = state.head
    rot = Rotation.from_rotvec([0, 0, r]) * Rotation.from_rotvec([0, y, 0]) * Rotation.from_rotvec([p, 0, 0])
    return rot.as_quat()


def _primitives(b: GLBBuilder, rest: np.ndarray, mesh, fields: np.ndarray, appearance=None,
                texture: np.ndarray | None = None, origin: np.ndarray | None = None) -> tuple[list, list, dict]:
    """One primitive per ICT material, with the morph targets.

    Parameters
    ----------
    rest : (V, 3) float
        The neutral face (mm).
    fields : (K, V, 3) float
        Morph-target displacements (mm).
    texture : (S, S, 3) uint8, optional
        The face skin's colour map (a photo face); without it, and for the back of
        the head, the skin's painted colours' maps.
    origin : (3,) float, optional
        Subtracted from the positions (m): the head node's pivot.

    Returns
    -------
    primitives, materials : list of dict
    extra : dict
        The document's asset, images, textures and samplers.
    """
    styles, _ = load_materials()
    colors = appearance_colors(mesh, appearance)
    origin = np.zeros(3) if origin is None else origin
    gl_materials, primitives = [], []
    images = GLBImages(b)
    tris, tmat = mesh.triangles, mesh.triangle_material
    # smooth normals (without them glTF viewers shade flat) and each target's change of them
    # (where a shape bends the skin, its shading follows)
    normals = vertex_normals(rest, tris, mesh.n_vertices).astype(np.float32)
    normal_deltas = [vertex_normals(rest + field, tris, mesh.n_vertices).astype(np.float32) - normals
                     for field in fields]
    skipped = left_out(mesh)
    maps = base_color_maps(mesh, appearance, texture)
    for k, name in enumerate(mesh.materials):
        sel = tmat == k
        if not sel.any() or name in skipped:
            continue
        style = styles.get(name)
        image = maps.get(name)
        textured = image is not None
        if textured:  # a glTF vertex has one uv: the vertices split on uv seams, as the still GLB's
            uniq, local = next((u, t) for n, u, t in material_parts(mesh) if n == name)
            used, uv_rows = uniq[:, 0], uniq[:, 1]
        else:
            used, local = np.unique(tris[sel], return_inverse=True)
        pos = (rest[used] * GLB_SCALE - origin).astype(np.float32)
        attrs = {"POSITION": b.add(pos, "VEC3", FLOAT, 34962, minmax=True),
                 "NORMAL": b.add(normals[used], "VEC3", FLOAT, 34962)}
        alpha = style.alpha if style else 1.0
        material = {"name": name, "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": style.metallic if style else 0.0,
            "roughnessFactor": style.roughness if style else 0.5},
            "alphaMode": "BLEND" if alpha < 1 else "OPAQUE", "doubleSided": alpha < 1}
        if textured:  # a photo's skin, or the skin's painted brows and cavities
            attrs["TEXCOORD_0"] = b.add(skin_uvs(mesh, name, uv_rows), "VEC2", FLOAT, 34962)
            material["pbrMetallicRoughness"]["baseColorTexture"] = {"index": images.index(image), "texCoord": 0}
        else:
            # the painted colours (eyes, brows, mouth) as linear COLOR_0 over a white base
            rgba = np.c_[srgb_to_linear(colors[used]), np.full(len(used), alpha)].astype(np.float32)
            attrs["COLOR_0"] = b.add(rgba, "VEC4", FLOAT, 34962)
        idx = b.add(local.astype(np.uint32).reshape(-1), "SCALAR", UINT, 34963)
        targets = [{"POSITION": b.sparse_target((fields[j][used] * GLB_SCALE).astype(np.float32)),
                    "NORMAL": b.sparse_target(normal_deltas[j][used], GLTF_NORMAL_DELTA_MIN)}
                   for j in range(len(fields))]
        gl_materials.append(material)
        primitives.append({"attributes": attrs, "indices": idx, "material": len(gl_materials) - 1,
                           "targets": targets})
    return primitives, gl_materials, {**images.fields(), "asset": asset(skipped)}


def animated_glb_bytes(animator, states: Iterable[RigState], fps: float, appearance=None) -> bytes:
    """The GLB of a face animated through a sequence of rig states."""
    rig = animator.rig
    names, fields = target_fields(animator)
    weights, quats = [], []
    for st in states:
        weights.append(state_weights(st, len(rig.muscle_names)))
        quats.append(_quat(st))
    weights = np.array(weights, dtype=np.float32)
    quats = np.array(quats, dtype=np.float32)
    times = (np.arange(len(weights)) / float(fps)).astype(np.float32)
    b = GLBBuilder()
    pivot = rig.head_pivot * GLB_SCALE
    primitives, gl_materials, extra = _primitives(b, rig.rest, rig.mesh, fields, appearance, origin=pivot)
    t_acc = b.add(times, "SCALAR", FLOAT, minmax=True)
    w_acc = b.add(weights.reshape(-1), "SCALAR", FLOAT)
    q_acc = b.add(quats, "VEC4", FLOAT)
    doc = {
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "head", "mesh": 0, "translation": pivot.tolist()}],
        "meshes": [{"name": "face", "primitives": primitives, "weights": [0.0] * len(names),
                    "extras": {"targetNames": names}}],
        "materials": gl_materials,
        "animations": [{"name": "clip", "samplers": [
            {"input": t_acc, "output": w_acc, "interpolation": "LINEAR"},
            {"input": t_acc, "output": q_acc, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}},
                         {"sampler": 1, "target": {"node": 0, "path": "rotation"}}]}],
        **extra,
    }
    return glb_container(doc, b)


def blendshape_glb_bytes(rest: np.ndarray, mesh, names: list[str], fields: np.ndarray, appearance=None,
                         texture: np.ndarray | None = None, extras: dict | None = None) -> bytes:
    """A face with named morph targets and no animation (a blendshape rig).

    Parameters
    ----------
    rest : (V, 3) float
        The neutral face (mm).
    names : list of str
        Target names (``mesh.extras.targetNames``, the convention Blender,
        three.js and Unity read).
    fields : (K, V, 3) float
        Their displacements (mm).
    """
    b = GLBBuilder()
    primitives, gl_materials, extra = _primitives(b, rest, mesh, fields, appearance, texture)
    doc = {
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "head", "mesh": 0}],
        "meshes": [{"name": "face", "primitives": primitives, "weights": [0.0] * len(names),
                    "extras": {"targetNames": list(names), **(extras or {})}}],
        "materials": gl_materials,
        **extra,
    }
    return glb_container(doc, b)


def write_animated_glb(path: str | Path, animator, states: Iterable[RigState], fps: float, appearance=None) -> Path:
    """Write an animated GLB atomically (``appearance``: the face's colours)."""
    return write_bytes_atomic(path, animated_glb_bytes(animator, states, fps, appearance))
