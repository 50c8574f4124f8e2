"""Face Studio: procedural, animatable 3D human faces from real face statistics.

The public entry points are :class:`studio.studio.Studio` (the facade) and
:class:`studio.face.Face`; the functional core lives in the subpackages:
``generic`` (the generic face and its MPEG-4 annotation), ``population``
(database, measures, PCA model), ``generators``, ``calibration``, ``io`` and
``render``.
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
