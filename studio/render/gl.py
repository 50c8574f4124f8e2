"""The OpenGL layer: an offscreen context, the face shader and its framebuffers.

Arrays in, pixels out; this module imports numpy and PyOpenGL and nothing
else of the studio's, so a render helper process (:mod:`.helper`) is drawing
within half a second of its start. Importing pyrender (and, through it,
trimesh, scipy.spatial and networkx) took 1.5 s of a 2-core machine before a
command's first picture; pyrender now only makes the context on platforms
other than headless EGL (``PYOPENGL_PLATFORM=osmesa``, a desktop display).

A face is drawn as one vertex buffer in one call: positions and normals change
per frame; colour (linear RGBA), roughness and metallic are per-vertex and
fixed. The shading is the glTF metallic-roughness model pyrender uses (white
base colour times the vertex colour, directional lights, an ambient term,
then a 1/2.2 gamma). Stills draw into a 4-sample framebuffer resolved by a
blit; clip frames draw without multisampling. Only the colour, and the depth
where asked for, is read back.

Everything here runs on one thread, the one that made the context (a
context stays bound to its first thread on EGL and OSMesa; see
../shared/FACTS.md): a :class:`Server` is that thread's whole state.
"""

from __future__ import annotations

import ctypes
import os
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..base.errors import StudioError

# Must be set before PyOpenGL is first imported (FACTS.md); a user's own
# choice (e.g. osmesa) wins.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("PYGLET_HEADLESS", "true")

#: Samples of an antialiased still (pyrender's count; 0 = none, a clip's draft).
SAMPLES = 4
#: Framebuffers kept per (size, samples): an app session draws a few sizes.
KEPT_TARGETS = 4

_VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec4 color;
layout(location = 3) in vec2 surface;
uniform mat4 view_projection;
out vec3 world;
out vec3 world_normal;
out vec4 tint;
out vec2 rough_metal;
void main() {
    gl_Position = view_projection * vec4(position, 1.0);
    world = position;
    world_normal = normal;
    tint = color;
    rough_metal = surface;
}
"""

# The glTF metallic-roughness BRDF: Schlick Fresnel, Smith-Schlick visibility
# with k = (r + 1)^2 / 8, a GGX distribution in alpha = r^2, a Lambert diffuse.
# The lights are summed in one fixed order: float addition is not associative,
# and an order that changed from one process to another changed pixels.
_FRAGMENT_SHADER = """
#version 330 core
const int LIGHTS = 4;
const float PI = 3.141592653589793;
const float DIELECTRIC = 0.04;
uniform vec3 camera;
uniform vec3 towards_light[LIGHTS];
uniform vec3 radiance[LIGHTS];
uniform vec3 ambient;
in vec3 world;
in vec3 world_normal;
in vec4 tint;
in vec2 rough_metal;
out vec4 frag_color;
void main() {
    float r = clamp(rough_metal.x, DIELECTRIC, 1.0);
    float metal = clamp(rough_metal.y, 0.0, 1.0);
    vec3 diffuse_colour = vec3(1.0 - DIELECTRIC) * (1.0 - metal);
    vec3 f0 = mix(vec3(DIELECTRIC), vec3(1.0), metal);
    vec3 n = normalize(world_normal);
    vec3 v = normalize(camera - world);
    float k = (r + 1.0) * (r + 1.0) / 8.0;
    float a2 = r * r * r * r;
    vec3 colour = vec3(0.0);
    for (int i = 0; i < LIGHTS; i++) {
        vec3 l = towards_light[i];  // unit vectors
        vec3 h = normalize(l + v);
        float nl = clamp(dot(n, l), 0.001, 1.0);
        float nv = clamp(abs(dot(n, v)), 0.001, 1.0);
        float nh = clamp(dot(n, h), 0.0, 1.0);
        float vh = clamp(dot(v, h), 0.0, 1.0);
        float q = 1.0 - vh;
        float q2 = q * q;
        vec3 fresnel = f0 + (1.0 - f0) * (q2 * q2 * q);
        float visibility = (nv / (nv * (1.0 - k) + k)) * (nl / (nl * (1.0 - k) + k));
        float denom = nh * nh * (a2 - 1.0) + 1.0;
        float distribution = a2 / (PI * denom * denom);
        vec3 diffuse = (1.0 - fresnel) * diffuse_colour / PI;
        vec3 specular = fresnel * visibility * distribution / (4.0 * nl * nv + 0.001);
        colour += nl * radiance[i] * (diffuse + specular);
    }
    colour = (colour + ambient) * tint.rgb;
    frag_color = clamp(vec4(pow(colour, vec3(1.0 / 2.2)), 1.0), 0.0, 1.0);
}
"""
LIGHT_COUNT = 4  #: the shader's LIGHTS


@dataclass(frozen=True)
class Camera:
    """What a draw sees and how it is lit (plain arrays: it crosses to a helper process)."""

    view_projection: np.ndarray  #: (4, 4) world to clip
    eye: np.ndarray  #: (3,) camera position, world
    towards_light: np.ndarray  #: (LIGHT_COUNT, 3) unit directions towards each light, world
    radiance: np.ndarray  #: (LIGHT_COUNT, 3) linear RGB
    ambient: np.ndarray  #: (3,) linear RGB
    background: tuple[float, float, float]  #: clear colour, sRGB
    near: float  #: clip planes (mm), to turn depth back into distances
    far: float


def perspective(yfov: float, znear: float, zfar: float) -> np.ndarray:
    """(4, 4) OpenGL projection of a square image."""
    t = np.tan(yfov / 2.0)
    p = np.zeros((4, 4))
    p[0, 0] = p[1, 1] = 1.0 / t
    p[2, 2] = (zfar + znear) / (znear - zfar)
    p[2, 3] = 2.0 * zfar * znear / (znear - zfar)
    p[3, 2] = -1.0
    return p


# --- contexts ---------------------------------------------------------------
class _EGLContext:
    """A surfaceless OpenGL 3.3 core context on EGL's first device (Mesa's
    llvmpipe on a machine without a GPU), as pyrender's EGL platform picks."""

    def __init__(self):
        from OpenGL import EGL
        from OpenGL.EGL.EXT.device_enumeration import eglQueryDevicesEXT
        from OpenGL.EGL.EXT.platform_base import eglGetPlatformDisplayEXT
        from OpenGL.EGL.EXT.platform_device import EGL_PLATFORM_DEVICE_EXT

        self._egl = EGL
        display = None
        if bool(eglQueryDevicesEXT):
            count = EGL.EGLint()
            devices = (EGL.EGLDeviceEXT * 8)()
            if eglQueryDevicesEXT(8, devices, ctypes.pointer(count)) and count.value > 0:
                display = eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[0], None)
        if not display:
            display = EGL.eglGetDisplay(EGL.EGL_DEFAULT_DISPLAY)
        major, minor = EGL.EGLint(), EGL.EGLint()
        if not display or not EGL.eglInitialize(display, ctypes.pointer(major), ctypes.pointer(minor)):
            raise StudioError("no EGL display to render on (is Mesa's libEGL installed?)")
        config_attributes = (EGL.EGLint * 13)(
            EGL.EGL_SURFACE_TYPE, EGL.EGL_PBUFFER_BIT, EGL.EGL_RED_SIZE, 8, EGL.EGL_GREEN_SIZE, 8,
            EGL.EGL_BLUE_SIZE, 8, EGL.EGL_DEPTH_SIZE, 24, EGL.EGL_RENDERABLE_TYPE, EGL.EGL_OPENGL_BIT, EGL.EGL_NONE)
        config, found = EGL.EGLConfig(), EGL.EGLint()
        if not EGL.eglChooseConfig(display, config_attributes, ctypes.pointer(config), 1, ctypes.pointer(found)) \
                or found.value < 1:
            raise StudioError("EGL offers no OpenGL configuration with 8-bit colour and a depth buffer")
        EGL.eglBindAPI(EGL.EGL_OPENGL_API)
        context_attributes = (EGL.EGLint * 7)(
            EGL.EGL_CONTEXT_MAJOR_VERSION, 3, EGL.EGL_CONTEXT_MINOR_VERSION, 3,
            EGL.EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL.EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL.EGL_NONE)
        context = EGL.eglCreateContext(display, config, EGL.EGL_NO_CONTEXT, context_attributes)
        if not context:
            raise StudioError("EGL could not make an OpenGL 3.3 core context")
        self._display, self._context = display, context
        self.make_current()

    def make_current(self) -> None:
        EGL = self._egl
        if not EGL.eglMakeCurrent(self._display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, self._context):
            raise StudioError("the EGL context cannot be made current (a surfaceless context is needed)")


class _PyrenderContext:
    """pyrender's offscreen context, for platforms other than EGL."""

    def __init__(self):
        import pyrender

        # (never freed: pyrender's clean-up can end a display other contexts share)
        self._renderer = pyrender.OffscreenRenderer(16, 16)
        self.make_current()

    def make_current(self) -> None:
        self._renderer._platform.make_current()


def make_context(platform: str | None = None):
    """An offscreen context, current on this thread: EGL directly, pyrender otherwise.

    Parameters
    ----------
    platform : str, optional
        ``"egl"`` or ``"pyrender"``; default: EGL when ``PYOPENGL_PLATFORM`` is
        egl (the studio's default).
    """
    if platform is None:
        platform = "egl" if os.environ.get("PYOPENGL_PLATFORM") == "egl" else "pyrender"
    if platform not in ("egl", "pyrender"):
        raise StudioError(f"platform must be 'egl' or 'pyrender', not {platform!r}")
    return _EGLContext() if platform == "egl" else _PyrenderContext()


def _compile(GL, vertex: str, fragment: str) -> int:
    shaders = []
    for kind, source in ((GL.GL_VERTEX_SHADER, vertex), (GL.GL_FRAGMENT_SHADER, fragment)):
        shader = GL.glCreateShader(kind)
        GL.glShaderSource(shader, source)
        GL.glCompileShader(shader)
        if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
            raise StudioError(f"face shader does not compile: {GL.glGetShaderInfoLog(shader).decode()}")
        shaders.append(shader)
    program = GL.glCreateProgram()
    for shader in shaders:
        GL.glAttachShader(program, shader)
    GL.glLinkProgram(program)
    if not GL.glGetProgramiv(program, GL.GL_LINK_STATUS):
        raise StudioError(f"face shader does not link: {GL.glGetProgramInfoLog(program).decode()}")
    for shader in shaders:
        GL.glDeleteShader(shader)
    return program


# --- GL objects -------------------------------------------------------------
class _Target:
    """A square framebuffer (colour RGBA8, depth 24), multisampled with a
    single-sample one to resolve into, or single-sample alone."""

    def __init__(self, GL, size: int, samples: int):
        self.size, self.samples = size, samples
        self.fbos = list(np.atleast_1d(GL.glGenFramebuffers(2 if samples else 1)))
        self.renderbuffers = list(np.atleast_1d(GL.glGenRenderbuffers(4 if samples else 2)))
        for k, fbo in enumerate(self.fbos):
            count = samples if k == 0 else 0
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
            for rb, fmt, attach in zip(self.renderbuffers[2 * k:2 * k + 2], (GL.GL_RGBA8, GL.GL_DEPTH_COMPONENT24),
                                       (GL.GL_COLOR_ATTACHMENT0, GL.GL_DEPTH_ATTACHMENT)):
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
                if count:
                    GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, count, fmt, size, size)
                else:
                    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, size, size)
                GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, attach, GL.GL_RENDERBUFFER, rb)
            status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
            if status != GL.GL_FRAMEBUFFER_COMPLETE:
                GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
                self.free(GL)
                raise StudioError(f"framebuffer of {size}² with {samples} samples incomplete (status {status})")
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)

    @property
    def draw_fbo(self) -> int:
        return self.fbos[0]

    @property
    def read_fbo(self) -> int:
        return self.fbos[-1]

    def free(self, GL) -> None:
        GL.glDeleteFramebuffers(len(self.fbos), self.fbos)
        GL.glDeleteRenderbuffers(len(self.renderbuffers), self.renderbuffers)


class _Mesh:
    """The vertex buffers of one face look: fixed colour and surface, moving
    positions and normals, triangle indices."""

    def __init__(self, GL, indices: np.ndarray, static: np.ndarray):
        self.n_vertices, self.count = len(static), int(indices.size)
        self.vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(self.vao)
        self.moving, fixed, ebo = GL.glGenBuffers(3)
        # positions and normals change each draw: one float32 (n, 6) buffer
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.moving)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, self.n_vertices * 24, None, GL.GL_STREAM_DRAW)
        for loc, offset in ((0, 0), (1, 12)):
            GL.glEnableVertexAttribArray(loc)
            GL.glVertexAttribPointer(loc, 3, GL.GL_FLOAT, False, 24, ctypes.c_void_p(offset))
        # colour (rgba) and roughness, metallic
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, fixed)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, static.nbytes, static, GL.GL_STATIC_DRAW)
        for loc, width, offset in ((2, 4, 0), (3, 2, 16)):
            GL.glEnableVertexAttribArray(loc)
            GL.glVertexAttribPointer(loc, width, GL.GL_FLOAT, False, 24, ctypes.c_void_p(offset))
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, indices.nbytes, indices, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        self.buffers = [self.moving, fixed, ebo]

    def free(self, GL) -> None:
        GL.glDeleteBuffers(3, self.buffers)
        GL.glDeleteVertexArrays(1, [self.vao])


def _checked(name: str, array, dtype, width: int) -> np.ndarray:
    a = np.ascontiguousarray(array, dtype=dtype)
    if a.ndim != 2 or a.shape[1] != width:
        raise StudioError(f"{name} must have shape (n, {width}), not {a.shape}")
    return a


class Server:
    """One thread's GL state: its context, the shader, framebuffers and meshes by id.

    Every method must be called on the thread that made the server (the
    renderer's GL thread, or a helper process's main thread); :meth:`call`
    takes a request as a name and arguments, as they arrive from a helper's
    pipe. The context is made at the first request that needs it.
    """

    def __init__(self, platform: str | None = None):
        self._platform = platform
        self._context = None
        self._program = None
        self._uniforms: dict[str, int] = {}
        self._targets: OrderedDict[tuple[int, int], _Target] = OrderedDict()
        self._meshes: dict[int, _Mesh] = {}

    def call(self, method: str, args: tuple):
        """``("prepare", (size, samples))``, ``("upload", (id, indices, static))``,
        ``("draw", (id, moving, camera, size, samples, depth))`` or ``("free", (id,))``."""
        if method not in ("prepare", "upload", "draw", "free"):
            raise StudioError(f"the GL server has no call {method!r}")
        return getattr(self, method)(*args)

    def _gl(self):
        from OpenGL import GL

        if self._context is None:
            self._context = make_context(self._platform)
            self._program = _compile(GL, _VERTEX_SHADER, _FRAGMENT_SHADER)
            self._uniforms = {name: GL.glGetUniformLocation(self._program, name) for name in
                              ("view_projection", "camera", "towards_light", "radiance", "ambient")}
        else:
            self._context.make_current()
        return GL

    def _target(self, GL, size: int, samples: int) -> _Target:
        key = (int(size), int(samples))
        if key in self._targets:
            self._targets.move_to_end(key)
        else:
            if len(self._targets) >= KEPT_TARGETS:
                self._targets.popitem(last=False)[1].free(GL)
            self._targets[key] = _Target(GL, *key)
        return self._targets[key]

    def prepare(self, size: int, samples: int) -> None:
        """Make the context, the shader and a ``size``² framebuffer now, and draw
        one throw-away triangle into it: Mesa's software rasteriser compiles the
        shader for its state at the first draw (0.1 s of a first 512² still).
        The first real draw then finds all of it made."""
        GL = self._gl()
        self._target(GL, size, samples)
        ident = -1  # (callers' ids are positive)
        corners = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
        self.upload(ident, np.arange(3, dtype=np.uint32), np.tile([0.5, 0.5, 0.5, 1.0, 0.5, 0.0], (3, 1)))
        camera = Camera(view_projection=np.eye(4), eye=np.array([0.0, 0.0, 2.0]),
                        towards_light=np.tile([0.0, 0.0, 1.0], (LIGHT_COUNT, 1)), radiance=np.ones((LIGHT_COUNT, 3)),
                        ambient=np.zeros(3), background=(0.0, 0.0, 0.0), near=1.0, far=3.0)
        self.draw(ident, np.hstack([corners, np.tile([0.0, 0.0, 1.0], (3, 1))]), camera, size, samples, True)
        self.free(ident)

    def upload(self, ident: int, indices: np.ndarray, static: np.ndarray) -> None:
        """Store a mesh: (T·3,) uint32 triangle ``indices`` into its (n, 6) float32
        ``static`` rows (linear RGBA, roughness, metallic), under ``ident``."""
        indices = np.ascontiguousarray(indices, dtype=np.uint32).ravel()
        static = _checked("static", static, np.float32, 6)
        if indices.size and int(indices.max()) >= len(static):
            raise StudioError("indices point past the mesh's vertices")
        GL = self._gl()
        if ident in self._meshes:
            self._meshes.pop(ident).free(GL)
        self._meshes[ident] = _Mesh(GL, indices, static)

    def free(self, ident: int) -> None:
        """Delete mesh ``ident`` (nothing if unknown)."""
        mesh = self._meshes.pop(ident, None)
        if mesh is not None:
            mesh.free(self._gl())

    def draw(self, ident: int, moving: np.ndarray, camera: Camera, size: int, samples: int,
             depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Draw mesh ``ident`` at (n, 6) float32 ``moving`` rows (position, normal).

        Returns
        -------
        color : (size, size, 3) uint8
            sRGB, top row first.
        depth : (size, size) float32 or None
            Distance along the viewing axis (mm), 0 where nothing was drawn;
            None unless ``depth``.
        """
        mesh = self._meshes.get(ident)
        if mesh is None:
            raise StudioError(f"no mesh {ident} was uploaded")
        moving = _checked("moving", moving, np.float32, 6)
        if len(moving) != mesh.n_vertices:
            raise StudioError(f"moving must have {mesh.n_vertices} rows, not {len(moving)}")
        GL = self._gl()
        target = self._target(GL, size, samples)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, target.draw_fbo)
        GL.glViewport(0, 0, size, size)
        GL.glClearColor(*camera.background, 1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glEnable(GL.GL_CULL_FACE)
        GL.glCullFace(GL.GL_BACK)
        GL.glDisable(GL.GL_BLEND)
        GL.glUseProgram(self._program)
        u = self._uniforms
        GL.glUniformMatrix4fv(u["view_projection"], 1, True, np.asarray(camera.view_projection, np.float32))
        GL.glUniform3fv(u["camera"], 1, np.asarray(camera.eye, np.float32))
        GL.glUniform3fv(u["towards_light"], LIGHT_COUNT, np.asarray(camera.towards_light, np.float32))
        GL.glUniform3fv(u["radiance"], LIGHT_COUNT, np.asarray(camera.radiance, np.float32))
        GL.glUniform3fv(u["ambient"], 1, np.asarray(camera.ambient, np.float32))
        GL.glBindVertexArray(mesh.vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, mesh.moving)
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, moving.nbytes, moving)
        GL.glDrawElements(GL.GL_TRIANGLES, mesh.count, GL.GL_UNSIGNED_INT, None)
        GL.glBindVertexArray(0)
        GL.glUseProgram(0)
        if samples:
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, target.draw_fbo)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, target.read_fbo)
            bits = GL.GL_COLOR_BUFFER_BIT | (GL.GL_DEPTH_BUFFER_BIT if depth else 0)
            GL.glBlitFramebuffer(0, 0, size, size, 0, 0, size, size, bits, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, target.read_fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        pixels = GL.glReadPixels(0, 0, size, size, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        color = np.ascontiguousarray(np.frombuffer(pixels, dtype=np.uint8).reshape(size, size, 3)[::-1])
        distance = None
        if depth:
            raw = GL.glReadPixels(0, 0, size, size, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
            d = np.frombuffer(raw, dtype=np.float32).reshape(size, size)[::-1]
            distance = _distance(d, camera.near, camera.far)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        return color, distance


def _distance(d: np.ndarray, near: float, far: float) -> np.ndarray:
    """(H, W) float32 distances along the view axis from [0, 1] window depths, 0 at the far plane."""
    ndc = 2.0 * d.astype(np.float64) - 1.0
    z = 2.0 * near * far / (far + near - ndc * (far - near))
    z[d >= 1.0] = 0.0
    return z.astype(np.float32)
