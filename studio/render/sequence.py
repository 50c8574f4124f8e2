"""Frame sequences: one face, one camera, many vertex positions.

A clip draws the same mesh from the same camera hundreds of times, so its
vertex buffers are uploaded once and each frame sends only the new positions
and normals: one draw call, no multisampling, no depth read back. A frame is
the still renderer's draft picture of the same vertices, to the byte (the
same :class:`.gl.Server` draws both; ``tests/test_render_sequence.py``).

The frames are drawn on the renderer's GL thread or its helper process; a
:class:`FrameSequence` may be used from any one thread.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future
from typing import Iterable, Iterator

import numpy as np

from ..base.errors import StudioError


class FrameSequence:
    """Renders many frames of one face from one camera (see the module's notes).

    Made by :meth:`FaceRenderer.sequence <studio.render.renderer.FaceRenderer.sequence>`;
    use it as a context manager (its GL buffers are freed on exit).
    """

    def __init__(self, renderer, backend, ident: int, gather: np.ndarray, camera, size: int):
        self._renderer, self._backend, self._ident = renderer, backend, ident
        self._gather, self._camera, self.size = gather, camera, size

    def _submit(self, vertices) -> Future:
        if self._ident is None:
            raise StudioError("the frame sequence is closed")
        r = self._renderer
        moving = r._moving(r._vertices(vertices), self._gather)
        return self._backend.submit("draw", self._ident, moving, self._camera, self.size, 0, False)

    def render(self, vertices: np.ndarray) -> np.ndarray:
        """(size, size, 3) uint8 sRGB frame of (V, 3) vertices (mm)."""
        return self._submit(vertices).result()[0]

    def frames(self, vertices: Iterable[np.ndarray], ahead: int = 2) -> Iterator[np.ndarray]:
        """Frames of a stream of vertex arrays, in order.

        Up to ``ahead`` frames are drawn on the GL thread (or the helper) while
        the caller's thread makes the next vertices and their normals.
        """
        pending: deque[Future] = deque()
        for v in vertices:
            pending.append(self._submit(v))
            if len(pending) > ahead:
                yield pending.popleft().result()[0]
        while pending:
            yield pending.popleft().result()[0]

    def close(self) -> None:
        if self._ident is not None:
            ident, self._ident = self._ident, None
            try:
                self._backend.submit("free", ident).result()
            except StudioError:  # a helper that stopped took its buffers with it
                pass

    def __enter__(self) -> "FrameSequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
