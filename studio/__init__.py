"""Face Studio: procedural, animatable 3D human faces from real face statistics.

The public entry points are :class:`studio.studio.Studio` (shared resources and
the generators) and :class:`studio.face.Face` (an immutable face). The layers,
bottom to top (docs/architecture.md; enforced by ``.importlinter``): ``base``
(errors, paths, checks, atomic writes, data files), ``generic`` (the face
model), the computing packages (``calibration``, ``population``, ``photo``,
``animation``, ``render``, ``speech``), ``generators``, ``face`` and
``studio``, ``formats`` (every file format), ``jobs`` (each command that
writes files) and the front ends ``cli`` and ``app``.
"""

__version__ = "0.1.0"

__all__ = ["Studio", "Face", "StudioError", "__version__"]


def __getattr__(name):  # lazy: keep `import studio` cheap for the CLI
    if name == "Studio":
        from .studio import Studio

        return Studio
    if name == "Face":
        from .face import Face

        return Face
    if name == "StudioError":
        from .base.errors import StudioError

        return StudioError
    raise AttributeError(name)
