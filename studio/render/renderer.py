"""Offscreen rendering of faces with pyrender.

OpenGL contexts stay bound to the thread that made them (pyrender cannot
release them on EGL/OSMesa; see ../shared/FACTS.md), while Streamlit and other
callers use many threads. So every GL call runs on one worker thread owned by
this module, and :func:`render_face` may be called from any thread.
"""

from __future__ import annotations

import logging
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..base.checks import check_size
from ..base.errors import StudioError
from ..generic.feature_points import FeaturePointSet, load_feature_points
from ..generic.mesh import GenericMesh, load_generic_mesh
from ..generic.appearance import MaterialStyle, linear_to_srgb, load_materials, srgb_to_linear
from ..generic.painting import vertex_colors
from .sequence import perspective

log = logging.getLogger(__name__)

# Must be set before PyOpenGL is first imported (FACTS.md); a user's own
# choice (e.g. osmesa) wins.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("PYGLET_HEADLESS", "true")

#: Smallest side the renderer draws (library callers: thumbnails, tests); users get 64 and up.
MIN_RENDER_SIZE = 16


@dataclass(frozen=True)
class View:
    """A camera orbiting the head: yaw turns towards the subject's left."""

    name: str
    yaw_deg: float
    pitch_deg: float = 0.0


VIEWS = {
    "front": View("front", 0.0),
    "three_quarter": View("three_quarter", 35.0),
    "profile": View("profile", 90.0),
}

# Framing of the generic head (mm): the camera looks at TARGET from DISTANCE;
# the vertical field of view spans FRAME_HEIGHT at the target's depth, from
# the neck to above the skull. Fixed for every face so crowds compare in size.
TARGET = np.array([0.0, 25.0, 10.0])
DISTANCE = 900.0
FRAME_HEIGHT = 290.0
BACKGROUND = (0.92, 0.92, 0.94)
#: Directional lights (white), each a direction towards the light in the
#: camera's frame (they turn with the view) and an intensity.
LIGHTS = (
    ((-0.55, 0.55, 1.0), 3.2),   # key: upper left of the camera
    ((0.8, 0.05, 0.8), 1.3),     # fill from the right
    ((0.0, 0.6, -1.0), 2.0),     # rim from behind
    ((0.0, -0.6, 0.8), 0.5),     # bounce from below
)
#: Ambient light (linear RGB).
AMBIENT = (0.18, 0.17, 0.17)


@dataclass
class RenderResult:
    """A rendered image and its camera."""

    color: np.ndarray  #: (H, W, 3) uint8 sRGB
    depth: np.ndarray  #: (H, W) float32, 0 where nothing was hit
    camera_pose: np.ndarray  #: (4, 4) camera-to-world
    yfov: float  #: vertical field of view, radians

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and camera depth of world points.

        Parameters
        ----------
        points : (n, 3) float

        Returns
        -------
        uv : (n, 2) float
            Column, row in pixels.
        depth : (n,) float
            Distance along the viewing axis.
        """
        h, w = self.depth.shape
        world_to_cam = np.linalg.inv(self.camera_pose)
        p = points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        z = -p[:, 2]
        f = 0.5 * h / np.tan(0.5 * self.yfov)
        u = w / 2 + f * p[:, 0] / z
        v = h / 2 - f * p[:, 1] / z
        return np.stack([u, v], axis=1), z

    def visible(self, points: np.ndarray, tolerance: float = 2.0) -> np.ndarray:
        """True for points not hidden behind rendered surfaces (depth test, mm)."""
        uv, z = self.project(points)
        h, w = self.depth.shape
        col = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
        row = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
        d = self.depth[row, col]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        return inside & ((d == 0) | (z <= d + tolerance))


def camera_pose(view: View) -> np.ndarray:
    """(4, 4) camera-to-world pose orbiting :data:`TARGET`."""
    yaw, pitch = np.radians(view.yaw_deg), np.radians(view.pitch_deg)
    ry = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    rx = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]])
    rot = ry @ rx
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = TARGET + rot @ np.array([0.0, 0.0, DISTANCE])
    return pose


class _Geometry:
    """Static per-material index data of the generic mesh, for fast primitives."""

    def __init__(self, mesh: GenericMesh, fdps: FeaturePointSet):
        styles, self.eye_style = load_materials()
        self.styles: list[tuple[MaterialStyle, np.ndarray, np.ndarray]] = []
        tris = mesh.triangles
        keep = []
        for k, name in enumerate(mesh.materials):
            style = styles.get(name)
            if style is None or not style.render:
                continue
            t = tris[mesh.triangle_material == k]
            used, local = np.unique(t, return_inverse=True)
            self.styles.append((style, used, local.reshape(-1, 3).astype(np.uint32)))
            keep.append(t)
        self.triangles = np.concatenate(keep)
        n_v, n_t = mesh.n_vertices, len(self.triangles)
        # face -> vertex incidence: vertex normals are one sparse product.
        self.incidence = sp.csr_matrix(
            (np.ones(3 * n_t, dtype=np.float32), (self.triangles.ravel(), np.repeat(np.arange(n_t), 3))),
            shape=(n_v, n_t),
        )
        self._corners = np.ascontiguousarray(self.triangles.T)
        self.mesh, self.fdps = mesh, fdps

    def vertex_normals(self, vertices: np.ndarray) -> np.ndarray:
        """(V, 3) float32 unit normals, each the area-weighted sum of its triangles'.

        In float32 and by coordinate rows (the GL takes float32; a clip's
        frames spend a quarter of their CPU time here).
        """
        x = np.ascontiguousarray(np.asarray(vertices).T, dtype=np.float32)  # (3, V)
        t = self._corners
        a = x[:, t[0]]
        e1, e2 = x[:, t[1]] - a, x[:, t[2]] - a
        cross = np.stack([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                          e1[0] * e2[1] - e1[1] * e2[0]], axis=1)
        n = self.incidence @ cross
        # elementwise, not a reduction: numpy may sum a reduction differently
        # with the arrays' memory alignment, and a pixel then with the process
        length = np.sqrt(n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1] + n[:, 2] * n[:, 2])
        return n / np.maximum(length, 1e-12)[:, None]

    def colors(self, skin_color, iris_color, brow_thickness: float = 1.0) -> np.ndarray:
        """(V, 4) linear RGBA vertex colours (painted once per look)."""
        key = tuple(None if c is None else tuple(float(x) for x in c) for c in (skin_color, iris_color)) + (
            float(brow_thickness),)
        cache = self.__dict__.setdefault("_color_cache", {})
        if len(cache) > 64:  # an app session trying many looks: keep memory bounded
            cache.clear()
        if key not in cache:
            rgb = vertex_colors(self.mesh, self.fdps, skin_color, iris_color, brow_thickness)
            cache[key] = np.c_[srgb_to_linear(rgb), np.ones(len(rgb))].astype(np.float32)
        return cache[key]


class FaceRenderer:
    """Renders generic-topology meshes; every call may come from any thread."""

    _lock = threading.Lock()
    _executor: ThreadPoolExecutor | None = None
    # Offscreen renderers (GL contexts) by (width, height, antialias), shared by
    # every FaceRenderer and never freed: pyrender's EGL clean-up terminates
    # the process-wide EGL display, so one renderer garbage-collected (e.g.
    # with a Studio dropped by a Streamlit cache) broke every other context.
    _offscreen: dict[tuple[int, int, bool], object] = {}

    def __init__(self, mesh: GenericMesh | None = None, fdps: FeaturePointSet | None = None):
        self._mesh = mesh or load_generic_mesh()
        self._fdps = fdps or load_feature_points()
        self._scenes: dict[tuple, tuple] = {}

    @cached_property
    def _geometry(self) -> _Geometry:
        return _Geometry(self._mesh, self._fdps)

    @classmethod
    def _worker(cls) -> ThreadPoolExecutor:
        with cls._lock:
            if cls._executor is None:
                cls._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="face-studio-gl")
            return cls._executor

    def warm_up(self, size: int = 512, antialias: bool = True) -> None:
        """Start making the GL context for ``size`` pictures on the GL thread and
        return at once (about 0.85 s on Mesa: it overlaps with the caller's work,
        e.g. the calibration, and the first :meth:`render` finds it made).
        A failure is left to that first render, which reports it."""
        check_size(size, minimum=MIN_RENDER_SIZE)
        if self._helper(int(size), bool(antialias)) is not None:
            return  # the helper process makes its context as it starts
        self._worker().submit(self._renderer, int(size), int(size), bool(antialias))

    def _helper(self, size: int, antialias: bool):
        """The helper process that draws this renderer's stills, or None
        (:mod:`.helper`: a one-shot command's, for the generic face only)."""
        if self._mesh is not load_generic_mesh() or self._fdps is not load_feature_points():
            return None
        from .helper import helper

        return helper(size, antialias, bool(self._offscreen) or self._executor is not None)

    def render(self, vertices: np.ndarray, view: str | View = "front", size: int = 512,
               skin_color: tuple[float, float, float] | None = None,
               iris_color: tuple[float, float, float] | None = None,
               only: frozenset[str] | None = None,
               cut_above_y: float | None = None, antialias: bool = True,
               brow_thickness: float = 1.0, colors: np.ndarray | None = None) -> RenderResult:
        """Render a face.

        Parameters
        ----------
        vertices : (V, 3) float
            Mesh in the generic topology, millimetres.
        view : str or View
            "front", "three_quarter" or "profile", or a :class:`View`.
        size : int
            Image width and height in pixels.
        skin_color, iris_color : (3,) float, optional
            sRGB colours overriding the material file's.
        only : frozenset of str, optional
            Render only these ICT materials (e.g. the mouth interior).
        cut_above_y : float, optional
            Leave out triangles with a vertex above this height (mm), to look
            inside (e.g. at the tongue below the upper teeth).
        brow_thickness : float
            Painted eyebrows, 0 (none) .. 1 (default) .. 2 (bushy).
        colors : (V, 3) float, optional
            sRGB vertex colours replacing the painted ones (e.g. a photo
            texture sampled at the vertices); the other colour arguments are
            then ignored.
        antialias : bool
            4x multisampling (default). Without it a 512² frame renders about
            twice as fast on Mesa's software rasteriser, with jagged silhouettes:
            the animation jobs' draft setting.

        Returns
        -------
        RenderResult
        """
        view = self._view(view)
        check_size(size, minimum=MIN_RENDER_SIZE)
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self._mesh.n_vertices, 3):
            raise StudioError(f"vertices must have shape ({self._mesh.n_vertices}, 3)")
        if not np.isfinite(vertices).all():
            raise StudioError("vertices contain NaN or infinite values")
        colors = self._check_look(brow_thickness, colors)
        remote = self._helper(int(size), bool(antialias))
        if remote is not None:
            return remote.call("render", vertices, view, int(size), skin_color, iris_color, only, cut_above_y,
                               bool(antialias), float(brow_thickness), colors)
        job = self._worker().submit(self._render_here, vertices, view, int(size), skin_color, iris_color, only,
                                    cut_above_y, bool(antialias), float(brow_thickness), colors)
        return job.result()

    def surface(self, vertices: np.ndarray, skin_color=None, iris_color=None,
                brow_thickness: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the renderer draws, as plain arrays (for a viewer elsewhere, e.g. WebGL).

        No OpenGL is involved: any thread may call this.

        Parameters
        ----------
        vertices : (V, 3) float
        skin_color, iris_color, brow_thickness
            As for :meth:`render`.

        Returns
        -------
        triangles : (T, 3) uint32
            The rendered triangles (hidden helper parts left out).
        normals : (V, 3) float32
            Unit vertex normals.
        colors : (V, 3) uint8
            Painted sRGB vertex colours.
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self._mesh.n_vertices, 3) or not np.isfinite(vertices).all():
            raise StudioError(f"vertices must be finite with shape ({self._mesh.n_vertices}, 3)")
        g = self._geometry
        linear = g.colors(skin_color, iris_color, brow_thickness)[:, :3]
        colors = np.rint(linear_to_srgb(linear) * 255).astype(np.uint8)
        return g.triangles.astype(np.uint32), g.vertex_normals(vertices).astype(np.float32), colors

    def sequence(self, view: str | View = "front", size: int = 512,
                 skin_color: tuple[float, float, float] | None = None,
                 iris_color: tuple[float, float, float] | None = None,
                 brow_thickness: float = 1.0, colors: np.ndarray | None = None):
        """A :class:`~studio.render.sequence.FrameSequence`: many frames of this
        mesh from one camera, fast (one draw a frame, no multisampling).

        The arguments are as for :meth:`render`; use the result as a context
        manager and call its ``render(vertices)`` or ``frames(iterable)``.
        """
        from .sequence import FrameSequence

        view = self._view(view)
        check_size(size, minimum=MIN_RENDER_SIZE)
        colors = self._check_look(brow_thickness, colors)
        remote = self._helper(int(size), False)
        if remote is not None:
            from .helper import RemoteSequence

            return RemoteSequence(remote, int(size), (view, int(size), skin_color, iris_color, brow_thickness, colors))
        g = self._geometry
        if colors is None:
            rgba = g.colors(skin_color, iris_color, brow_thickness)
        else:
            rgba = np.c_[srgb_to_linear(colors), np.ones(len(colors))].astype(np.float32)
        # the primitives of the still renderer, end to end: a vertex shared by
        # two materials appears once for each
        gather, indices, static, start = [], [], [], 0
        for style, used, local in g.styles:
            gather.append(used)
            indices.append(local + start)
            surface = np.tile([style.roughness, style.metallic], (len(used), 1))
            static.append(np.hstack([rgba[used], surface]))
            start += len(used)
        pose = camera_pose(view)
        yfov = 2.0 * np.arctan(0.5 * FRAME_HEIGHT / DISTANCE)
        projection = perspective(yfov, DISTANCE * 0.5, DISTANCE * 1.6)
        setup = dict(
            n_vertices=start, indices=np.ascontiguousarray(np.concatenate(indices), dtype=np.uint32),
            static=np.ascontiguousarray(np.concatenate(static), dtype=np.float32),
            view_projection=projection @ np.linalg.inv(pose), camera=pose[:3, 3],
            lights=np.array([_light_pose(pose, np.array(d))[:3, 2] for d, _ in LIGHTS]),  # unit
            radiance=np.array([[i, i, i] for _, i in LIGHTS], dtype=np.float64),
            ambient=np.array(AMBIENT), background=BACKGROUND)
        return FrameSequence(self, g, int(size), np.concatenate(gather), setup)

    def _view(self, view: str | View) -> View:
        if isinstance(view, str):
            if view not in VIEWS:
                raise StudioError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
            view = VIEWS[view]
        return view

    def _check_look(self, brow_thickness, colors) -> np.ndarray | None:
        """Check the brow thickness and optional (V, 3) colours; the colours as float."""
        if not isinstance(brow_thickness, (int, float)) or not 0 <= brow_thickness <= 5:
            raise StudioError("brow_thickness must be a number from 0 to 5")
        if colors is None:
            return None
        colors = np.asarray(colors, dtype=np.float64)
        if colors.shape != (self._mesh.n_vertices, 3) or not np.isfinite(colors).all():
            raise StudioError(f"colors must be finite with shape ({self._mesh.n_vertices}, 3)")
        return colors

    # --- worker thread only -------------------------------------------------
    def _sequence_here(self, size: int, setup: dict):
        from .sequence import _GLFrames

        return _GLFrames(self._renderer(size, size, False), size, **setup)

    def _renderer(self, width: int, height: int, antialias: bool):
        import pyrender

        _multisampling.install()
        key = (width, height, antialias)
        if key not in self._offscreen:
            self._offscreen[key] = pyrender.OffscreenRenderer(width, height)
        _multisampling.samples = 4 if antialias else 0  # read when its framebuffer is made
        return self._offscreen[key]

    def _render_here(self, vertices, view, size, skin_color, iris_color, only, cut_above_y,
                     antialias=True, brow_thickness=1.0, colors=None) -> RenderResult:
        geo = self._geometry
        normals = geo.vertex_normals(vertices)
        renderer = self._renderer(size, size, antialias)
        if cut_above_y is None:
            # Animation path: one scene per look, size and renderer (GL objects
            # belong to one context), its vertex buffers rewritten in place.
            key = (size, None if skin_color is None else tuple(skin_color),
                   None if iris_color is None else tuple(iris_color), only, antialias, brow_thickness,
                   None if colors is None else hash(colors.tobytes()))
            if key not in self._scenes:
                if len(self._scenes) > 16:  # many looks tried in one session: free the GL buffers
                    self._release_scenes()
                self._scenes[key] = self._build_scene(vertices, normals, skin_color, iris_color, only, None,
                                                      brow_thickness, colors)
            staged = self._scenes[key]
            renderer._platform.make_current()
            self._upload(staged, vertices, normals)
        else:
            staged = self._build_scene(vertices, normals, skin_color, iris_color, only, cut_above_y, brow_thickness,
                                       colors)
        scene, prims, camera, lights = staged
        pose = camera_pose(view)
        scene.set_pose(camera, pose)
        for node, direction in lights:
            scene.set_pose(node, _light_pose(pose, direction))
        color, depth = renderer.render(scene)
        return RenderResult(color=np.ascontiguousarray(color[:, :, :3]), depth=depth,
                            camera_pose=pose, yfov=camera.camera.yfov)

    def _build_scene(self, vertices, normals, skin_color, iris_color, only, cut_above_y, brow_thickness=1.0,
                     colors=None):
        import pyrender

        geo = self._geometry
        rgba = (geo.colors(skin_color, iris_color, brow_thickness) if colors is None
                else np.c_[srgb_to_linear(colors), np.ones(len(colors))].astype(np.float32))
        scene = _ordered_scene_class()(bg_color=[*BACKGROUND, 1.0], ambient_light=list(AMBIENT))
        prims = []
        for order, (style, used, local) in enumerate(geo.styles):
            if only is not None and style.name not in only:
                continue
            if cut_above_y is not None:
                local = local[(vertices[used][local][:, :, 1] <= cut_above_y).all(axis=1)]
                if not len(local):
                    continue
            # the colour is all in the vertex colours (materials, eyes, brows, mouth)
            material = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[1.0, 1.0, 1.0, 1.0],
                metallicFactor=float(style.metallic),
                roughnessFactor=float(style.roughness),
            )
            vcol = rgba[used]
            prim = pyrender.Primitive(
                positions=vertices[used].astype(np.float32),
                normals=normals[used].astype(np.float32),
                indices=local,
                color_0=vcol,
                material=material,
            )
            scene.add(pyrender.Mesh([prim]), name=f"{order:03d} {style.name}")
            prims.append((prim, used, vcol))
        yfov = 2.0 * np.arctan(0.5 * FRAME_HEIGHT / DISTANCE)
        camera = scene.add(pyrender.PerspectiveCamera(yfov=yfov, znear=DISTANCE * 0.5, zfar=DISTANCE * 1.6))
        lights = []
        for k, (direction, intensity) in enumerate(LIGHTS):
            # named in LIGHTS' order: the scene binds them by name (see _ordered_scene_class)
            node = scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=intensity), name=f"{k:03d} light")
            lights.append((node, np.array(direction)))
        return scene, prims, camera, lights

    def _release_scenes(self) -> None:
        """Free the GL buffers of the cached animation scenes (worker thread)."""
        for _, prims, _, _ in self._scenes.values():
            for prim, _, _ in prims:
                if prim._in_context():
                    prim._remove_from_context()
        self._scenes.clear()

    def _upload(self, staged, vertices, normals) -> None:
        """Rewrite the vertex buffers of a built scene (pyrender keeps them on the GPU
        once drawn; setting ``positions`` alone would not re-upload)."""
        from OpenGL import GL

        _, prims, _, _ = staged
        for prim, used, vcol in prims:
            prim.positions = vertices[used].astype(np.float32)
            prim.normals = normals[used].astype(np.float32)
            if not prim._in_context():
                continue  # first draw uploads everything
            parts = [prim.positions, prim.normals] + ([vcol] if vcol is not None else [])
            data = np.ascontiguousarray(np.hstack(parts).astype(np.float32).ravel())
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, prim._buffers[0])
            GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)


def _ordered_scene_class():
    """A pyrender Scene that draws its meshes and binds its lights in the
    order they were added.

    pyrender keeps mesh nodes in a set and sorts opaque ones by their pose,
    which ties for the face's parts, so they were drawn in an order set by
    memory addresses. Where two parts meet at equal depth the first drawn
    wins, so a pixel could change by a grey level from one process to
    another: a crowd made on two workers was not byte-identical to one made
    on one. Mesh nodes are named ``NNN material`` and drawn by name.

    Its light nodes are a set too, iterated in the order of the nodes'
    addresses, and that order is the order of the shader's uniform array
    ``directional_lights[i]`` and so of its float32 sum over the lights.
    Float addition is not associative: with the four lights bound in another
    order, 1 to 3 pixels of a 256² or 512² face came out a grey level apart,
    so the same seed gave different PNGs in two processes. Light nodes are
    named ``NNN light`` and bound by name.
    """
    global _OrderedScene
    if _OrderedScene is None:
        import pyrender

        class OrderedScene(pyrender.Scene):
            @property
            def mesh_nodes(self):
                return sorted(self._mesh_nodes, key=lambda n: n.name or "")

            @property
            def light_nodes(self):
                # pyrender only iterates this (binding uniforms, shadow passes)
                return sorted(super().light_nodes, key=lambda n: n.name or "")

        _OrderedScene = OrderedScene
    return _OrderedScene


_OrderedScene = None


class _Multisampling:
    """pyrender makes every offscreen framebuffer with 4 samples; this wraps the
    one GL call it uses so the studio chooses the count (0 = none) per renderer.
    Only the GL worker thread renders, so one attribute suffices."""

    def __init__(self):
        self.samples = 4
        self._installed = False

    def install(self) -> None:
        if self._installed:
            return
        import pyrender.renderer as pyrender_renderer

        original = pyrender_renderer.glRenderbufferStorageMultisample

        def storage(target, _samples, internal_format, width, height):
            return original(target, self.samples, internal_format, width, height)

        pyrender_renderer.glRenderbufferStorageMultisample = storage
        self._installed = True


_multisampling = _Multisampling()


def _light_pose(camera: np.ndarray, towards_light_cam: np.ndarray) -> np.ndarray:
    """Pose of a directional light shining from a camera-frame direction."""
    d = camera[:3, :3] @ (towards_light_cam / np.linalg.norm(towards_light_cam))
    z = d  # pyrender lights shine along their -z
    x = np.cross([0.0, 1.0, 0.0], z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    return pose


_default: FaceRenderer | None = None
_default_lock = threading.Lock()


def default_renderer() -> FaceRenderer:
    """The shared renderer of the generic face."""
    global _default
    with _default_lock:
        if _default is None:
            _default = FaceRenderer()
        return _default


def render_face(vertices: np.ndarray, view: str | View = "front", size: int = 512, **kwargs) -> RenderResult:
    """Render with the shared renderer (thread-safe); see :meth:`FaceRenderer.render`."""
    return default_renderer().render(vertices, view, size, **kwargs)
