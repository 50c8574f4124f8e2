"""Fast frame sequences: one face, one camera, many vertex positions.

A clip renders the same mesh from the same camera hundreds of times, so the
per-frame work should be the new positions and normals and nothing else.
pyrender's general scene renderer sets every light's and material's uniforms
for each of its primitives on every frame and reads the depth buffer back;
under Mesa's software rasteriser that fixed cost was larger than the drawing.
Here the whole visible mesh is one vertex buffer with its material (roughness,
metallic) as a vertex attribute, drawn with one call into a plain framebuffer,
and only the colour is read back. The shading is the same metallic-roughness
model the still renderer uses (a white base colour, directional lights, an
ambient term, times the vertex colour, then a 1/2.2 gamma), so a clip's frame
matches the still of the same vertices (``tests/test_render_sequence.py``
keeps them within a few grey levels).

Every GL call runs on the renderer's GL thread (see :mod:`.renderer`); a
:class:`FrameSequence` may be used from any one thread.
"""

from __future__ import annotations

import ctypes
import logging
from collections import deque
from typing import Iterable, Iterator

import numpy as np

from ..base.errors import StudioError

log = logging.getLogger(__name__)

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


def _compile(GL, vertex: str, fragment: str) -> int:
    shaders = []
    for kind, source in ((GL.GL_VERTEX_SHADER, vertex), (GL.GL_FRAGMENT_SHADER, fragment)):
        shader = GL.glCreateShader(kind)
        GL.glShaderSource(shader, source)
        GL.glCompileShader(shader)
        if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
            raise StudioError(f"frame shader does not compile: {GL.glGetShaderInfoLog(shader).decode()}")
        shaders.append(shader)
    program = GL.glCreateProgram()
    for shader in shaders:
        GL.glAttachShader(program, shader)
    GL.glLinkProgram(program)
    if not GL.glGetProgramiv(program, GL.GL_LINK_STATUS):
        raise StudioError(f"frame shader does not link: {GL.glGetProgramInfoLog(program).decode()}")
    for shader in shaders:
        GL.glDeleteShader(shader)
    return program


def perspective(yfov: float, znear: float, zfar: float) -> np.ndarray:
    """(4, 4) OpenGL projection of a square image (the still renderer's camera)."""
    t = np.tan(yfov / 2.0)
    p = np.zeros((4, 4))
    p[0, 0] = p[1, 1] = 1.0 / t
    p[2, 2] = (zfar + znear) / (znear - zfar)
    p[2, 3] = 2.0 * zfar * znear / (znear - zfar)
    p[3, 2] = -1.0
    return p


class _GLFrames:
    """The GL objects of one sequence (made, used and freed on the GL thread)."""

    def __init__(self, context, size: int, n_vertices: int, indices: np.ndarray, static: np.ndarray,
                 view_projection: np.ndarray, camera: np.ndarray, lights: np.ndarray, radiance: np.ndarray,
                 ambient: np.ndarray, background: tuple[float, float, float]):
        from OpenGL import GL

        self.context, self.size, self.count = context, size, int(indices.size)
        self.background = background
        context._platform.make_current()
        self.program = _compile(GL, _VERTEX_SHADER, _FRAGMENT_SHADER)
        self.vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(self.vao)
        self.moving, fixed, self.ebo = GL.glGenBuffers(3)
        # positions and normals change each frame: one float32 (n, 6) buffer
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.moving)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, n_vertices * 24, None, GL.GL_STREAM_DRAW)
        for loc, offset in ((0, 0), (1, 12)):
            GL.glEnableVertexAttribArray(loc)
            GL.glVertexAttribPointer(loc, 3, GL.GL_FLOAT, False, 24, ctypes.c_void_p(offset))
        # colour (rgba) and roughness, metallic: fixed for the sequence
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, fixed)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, static.nbytes, static, GL.GL_STATIC_DRAW)
        for loc, width, offset in ((2, 4, 0), (3, 2, 16)):
            GL.glEnableVertexAttribArray(loc)
            GL.glVertexAttribPointer(loc, width, GL.GL_FLOAT, False, 24, ctypes.c_void_p(offset))
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, indices.nbytes, indices, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        self.buffers = (self.moving, fixed, self.ebo)
        self.fbo = GL.glGenFramebuffers(1)
        self.renderbuffers = GL.glGenRenderbuffers(2)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo)
        for rb, fmt, attach in zip(self.renderbuffers, (GL.GL_RGBA8, GL.GL_DEPTH_COMPONENT24),
                                   (GL.GL_COLOR_ATTACHMENT0, GL.GL_DEPTH_ATTACHMENT)):
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, size, size)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, attach, GL.GL_RENDERBUFFER, rb)
        status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            self.free()
            raise StudioError(f"frame buffer of {size}² incomplete (status {status})")
        GL.glUseProgram(self.program)
        where = lambda name: GL.glGetUniformLocation(self.program, name)  # noqa: E731
        GL.glUniformMatrix4fv(where("view_projection"), 1, True, view_projection.astype(np.float32))
        GL.glUniform3fv(where("camera"), 1, camera.astype(np.float32))
        GL.glUniform3fv(where("towards_light"), len(lights), lights.astype(np.float32))
        GL.glUniform3fv(where("radiance"), len(radiance), radiance.astype(np.float32))
        GL.glUniform3fv(where("ambient"), 1, ambient.astype(np.float32))
        GL.glUseProgram(0)

    def draw(self, moving: np.ndarray) -> np.ndarray:
        from OpenGL import GL

        size = self.size
        self.context._platform.make_current()
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo)
        GL.glViewport(0, 0, size, size)
        GL.glClearColor(*self.background, 1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glEnable(GL.GL_CULL_FACE)
        GL.glCullFace(GL.GL_BACK)
        GL.glDisable(GL.GL_BLEND)
        GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
        GL.glUseProgram(self.program)
        GL.glBindVertexArray(self.vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.moving)
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, moving.nbytes, moving)
        GL.glDrawElements(GL.GL_TRIANGLES, self.count, GL.GL_UNSIGNED_INT, None)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        pixels = GL.glReadPixels(0, 0, size, size, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        GL.glBindVertexArray(0)
        GL.glUseProgram(0)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        image = np.frombuffer(pixels, dtype=np.uint8).reshape(size, size, 3)
        return np.ascontiguousarray(image[::-1])

    def free(self) -> None:
        from OpenGL import GL

        self.context._platform.make_current()
        GL.glDeleteFramebuffers(1, [self.fbo])
        GL.glDeleteRenderbuffers(2, list(self.renderbuffers))
        GL.glDeleteBuffers(3, list(self.buffers))
        GL.glDeleteVertexArrays(1, [self.vao])
        GL.glDeleteProgram(self.program)


class FrameSequence:
    """Renders many frames of one face from one camera (see the module's notes).

    Made by :meth:`FaceRenderer.sequence <studio.render.renderer.FaceRenderer.sequence>`;
    use it as a context manager (its GL objects are freed on exit).
    """

    def __init__(self, renderer, geometry, size: int, gather: np.ndarray, setup: dict):
        self._renderer, self._geometry, self.size = renderer, geometry, size
        self._gather = gather
        self._gl = renderer._worker().submit(renderer._sequence_here, size, setup).result()

    def _moving(self, vertices: np.ndarray) -> np.ndarray:
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self._geometry.mesh.n_vertices, 3) or not np.isfinite(vertices).all():
            raise StudioError(f"vertices must be finite with shape ({self._geometry.mesh.n_vertices}, 3)")
        normals = self._geometry.vertex_normals(vertices)
        g = self._gather
        return np.ascontiguousarray(np.hstack([vertices[g], normals[g]]), dtype=np.float32)

    def render(self, vertices: np.ndarray) -> np.ndarray:
        """(size, size, 3) uint8 sRGB frame of (V, 3) vertices (mm)."""
        return self._renderer._worker().submit(self._draw, self._moving(vertices)).result()

    def frames(self, vertices: Iterable[np.ndarray], ahead: int = 2) -> Iterator[np.ndarray]:
        """Frames of a stream of vertex arrays, in order.

        Up to ``ahead`` frames are drawn on the GL thread while the caller's
        thread makes the next vertices and their normals (the two overlap on a
        multi-core machine; the normals here balance the two threads' work).
        """
        pending: deque = deque()
        worker = self._renderer._worker()
        for v in vertices:
            pending.append(worker.submit(self._draw, self._moving(v)))
            if len(pending) > ahead:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()

    def _draw(self, moving: np.ndarray) -> np.ndarray:
        if self._gl is None:
            raise StudioError("the frame sequence is closed")
        return self._gl.draw(moving)

    def close(self) -> None:
        if self._gl is not None:
            gl, self._gl = self._gl, None
            self._renderer._worker().submit(gl.free).result()

    def __enter__(self) -> "FrameSequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
