"""Offscreen rendering of faces: the camera, the looks, and where the GL runs.

This module turns a face (vertices, a look, a view) into the arrays the GL
layer draws (:mod:`.gl`): the visible triangles with their materials, the
vertex colours, the camera and lights. The drawing itself happens on one GL
thread of this process (a context stays bound to the thread that made it on
EGL and OSMesa; see ../shared/FACTS.md), or in a render helper process
(:mod:`.helper`) where a front end allows one. Both run the same
:class:`.gl.Server`, so the pictures are the same bytes; any thread may call
:func:`render_face`.
"""

from __future__ import annotations

import itertools
import logging
import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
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
from . import gl

log = logging.getLogger(__name__)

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


class _LocalGL:
    """This process's GL thread and its :class:`.gl.Server` (one per process)."""

    _lock = threading.Lock()
    _instance: "_LocalGL | None" = None

    def __init__(self):
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="face-studio-gl")
        self._server = gl.Server()

    @classmethod
    def get(cls) -> "_LocalGL":
        with cls._lock:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    @classmethod
    def running(cls) -> bool:
        return cls._instance is not None

    def submit(self, method: str, *args) -> Future:
        return self._executor.submit(self._server.call, method, args)


#: Mesh ids, unique in this process (a helper serves every renderer of it).
_mesh_ids = itertools.count(1)


class FaceRenderer:
    """Renders generic-topology meshes; every call may come from any thread."""

    #: Looks kept uploaded per renderer (an app session trying many: bounded GL memory).
    KEPT_LOOKS = 16

    def __init__(self, mesh: GenericMesh | None = None, fdps: FeaturePointSet | None = None):
        self._mesh = mesh or load_generic_mesh()
        self._fdps = fdps or load_feature_points()
        self._lock = threading.Lock()
        # (look, only) -> (backend, mesh id, gather): uploaded vertex buffers
        self._uploaded: OrderedDict[tuple, tuple] = OrderedDict()

    @cached_property
    def _geometry(self) -> _Geometry:
        return _Geometry(self._mesh, self._fdps)

    def _backend(self, size: int, samples: int):
        """Where this draw runs: the helper process (if a front end allowed one)
        or this process's GL thread."""
        from .helper import helper

        remote = helper(size, samples, _LocalGL.running())
        return remote if remote is not None else _LocalGL.get()

    def warm_up(self, size: int = 512, antialias: bool = True) -> None:
        """Start making the GL context and a ``size``² framebuffer and return at
        once: it overlaps with the caller's work (e.g. the calibration), and the
        first :meth:`render` finds them made. A failure is left to that first
        render, which reports it."""
        check_size(size, minimum=MIN_RENDER_SIZE)
        samples = gl.SAMPLES if antialias else 0
        self._backend(int(size), samples).submit("prepare", int(size), samples)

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
        vertices = self._vertices(vertices)
        colors = self._check_look(brow_thickness, colors)
        if only is not None:
            only = frozenset(only)
        if cut_above_y is not None and not np.isfinite(cut_above_y):
            raise StudioError("cut_above_y must be a finite height (mm)")
        samples = gl.SAMPLES if antialias else 0
        camera, pose, yfov = _camera(view)
        look = (skin_color, iris_color, float(brow_thickness), colors)
        backend = self._backend(int(size), samples)
        with self._lock:  # the upload, the draw and any free go to the backend in this order
            ident, gather, fresh = self._mesh_for(backend, look, only, vertices if cut_above_y is not None else None,
                                                  cut_above_y)
            job = backend.submit("draw", ident, self._moving(vertices, gather), camera, int(size), samples, True)
            if fresh:
                backend.submit("free", ident)
        color, depth = job.result()
        return RenderResult(color=color, depth=depth, camera_pose=pose, yfov=yfov)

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
        vertices = self._vertices(vertices)
        g = self._geometry
        linear = g.colors(skin_color, iris_color, brow_thickness)[:, :3]
        colors = np.rint(linear_to_srgb(linear) * 255).astype(np.uint8)
        return g.triangles.astype(np.uint32), g.vertex_normals(vertices).astype(np.float32), colors

    def sequence(self, view: str | View = "front", size: int = 512,
                 skin_color: tuple[float, float, float] | None = None,
                 iris_color: tuple[float, float, float] | None = None,
                 brow_thickness: float = 1.0, colors: np.ndarray | None = None):
        """A :class:`~studio.render.sequence.FrameSequence`: many frames of this
        mesh from one camera, fast (one draw a frame, no multisampling, no depth).

        The arguments are as for :meth:`render`; use the result as a context
        manager and call its ``render(vertices)`` or ``frames(iterable)``.
        """
        from .sequence import FrameSequence

        view = self._view(view)
        check_size(size, minimum=MIN_RENDER_SIZE)
        colors = self._check_look(brow_thickness, colors)
        backend = self._backend(int(size), 0)
        ident, gather, static, indices = next(_mesh_ids), *self._arrays((skin_color, iris_color,
                                                                         float(brow_thickness), colors), None)
        backend.submit("upload", ident, indices, static).result()
        return FrameSequence(self, backend, ident, gather, _camera(view)[0], int(size))

    # --- arrays for the GL layer ---------------------------------------------
    def _vertices(self, vertices) -> np.ndarray:
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self._mesh.n_vertices, 3):
            raise StudioError(f"vertices must have shape ({self._mesh.n_vertices}, 3)")
        if not np.isfinite(vertices).all():
            raise StudioError("vertices contain NaN or infinite values")
        return vertices

    def _moving(self, vertices: np.ndarray, gather: np.ndarray) -> np.ndarray:
        """(n, 6) float32 positions and normals of the drawn vertices."""
        normals = self._geometry.vertex_normals(vertices)
        return np.ascontiguousarray(np.hstack([vertices[gather], normals[gather]]), dtype=np.float32)

    def _arrays(self, look: tuple, only: frozenset | None, vertices=None, cut_above_y=None):
        """The drawn vertices of a look: gather (n,) into the mesh's vertices,
        static (n, 6) float32 (linear RGBA, roughness, metallic), indices (T·3,)
        uint32. The materials end to end in the material file's order (a
        vertex shared by two appears once for each): the draw order is fixed,
        so the pixels are."""
        skin_color, iris_color, brow_thickness, colors = look
        g = self._geometry
        if colors is None:
            rgba = g.colors(skin_color, iris_color, brow_thickness)
        else:
            rgba = np.c_[srgb_to_linear(colors), np.ones(len(colors))].astype(np.float32)
        gather, indices, static, start = [], [], [], 0
        for style, used, local in g.styles:
            if only is not None and style.name not in only:
                continue
            if cut_above_y is not None:
                local = local[(vertices[used][local][:, :, 1] <= cut_above_y).all(axis=1)]
            gather.append(used)
            indices.append(local.ravel() + start)
            surface = np.tile(np.array([style.roughness, style.metallic], dtype=np.float32), (len(used), 1))
            static.append(np.hstack([rgba[used], surface]))
            start += len(used)
        if not gather:
            return (np.zeros(0, dtype=np.int64), np.zeros((0, 6), dtype=np.float32), np.zeros(0, dtype=np.uint32))
        return (np.concatenate(gather), np.ascontiguousarray(np.concatenate(static), dtype=np.float32),
                np.ascontiguousarray(np.concatenate(indices), dtype=np.uint32))

    def _mesh_for(self, backend, look: tuple, only, vertices, cut_above_y) -> tuple[int, np.ndarray, bool]:
        """The id and gather of the uploaded mesh of a look (uploading it if new),
        and whether it is a one-off to free after its draw (a cut). Under the lock."""
        if cut_above_y is not None:
            ident, (gather, static, indices) = next(_mesh_ids), self._arrays(look, only, vertices, cut_above_y)
            backend.submit("upload", ident, indices, static)
            return ident, gather, True
        skin_color, iris_color, brow_thickness, colors = look
        key = (None if skin_color is None else tuple(float(c) for c in skin_color),
               None if iris_color is None else tuple(float(c) for c in iris_color), brow_thickness,
               None if colors is None else hash(colors.tobytes()), only)
        entry = self._uploaded.get(key)
        if entry is not None and entry[0] is backend:
            self._uploaded.move_to_end(key)
            return entry[1], entry[2], False
        for old, (where, ident, _) in list(self._uploaded.items()):
            if where is not backend:  # a helper that stopped: its meshes went with it
                del self._uploaded[old]
        if len(self._uploaded) >= self.KEPT_LOOKS:
            _, (_, ident, _) = self._uploaded.popitem(last=False)
            backend.submit("free", ident)
        ident, (gather, static, indices) = next(_mesh_ids), self._arrays(look, only)
        backend.submit("upload", ident, indices, static)
        self._uploaded[key] = (backend, ident, gather)
        return ident, gather, False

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


def _camera(view: View) -> tuple[gl.Camera, np.ndarray, float]:
    """The GL camera of a view, its (4, 4) camera-to-world pose and vertical field of view."""
    pose = camera_pose(view)
    yfov = 2.0 * np.arctan(0.5 * FRAME_HEIGHT / DISTANCE)
    near, far = DISTANCE * 0.5, DISTANCE * 1.6
    towards = np.array([pose[:3, :3] @ (np.array(d) / np.linalg.norm(d)) for d, _ in LIGHTS])
    camera = gl.Camera(view_projection=gl.perspective(yfov, near, far) @ np.linalg.inv(pose), eye=pose[:3, 3],
                       towards_light=towards, radiance=np.array([[i, i, i] for _, i in LIGHTS], dtype=np.float64),
                       ambient=np.array(AMBIENT), background=BACKGROUND, near=near, far=far)
    return camera, pose, yfov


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
