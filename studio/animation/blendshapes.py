"""A face's ARKit blendshapes (``generic_face/arkit_blendshapes.toml``): the
ICT expression shapes mapped to Apple's 52 names. (Work in progress: the GLB
export with the MPEG-4 visemes comes next.)"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..io.datafile import load_versioned_toml, named_tables
from ..paths import generic_face_dir

FILE_NAME = "arkit_blendshapes.toml"
ARKIT_COUNT = 52


@dataclass(frozen=True)
class ArkitShape:
    name: str
    ict: tuple[str, ...]  #: ICT expression shapes summed; empty: not in the ICT model


def parse_arkit_shapes(doc: dict, ict_names: tuple[str, ...], where: str = FILE_NAME) -> tuple[ArkitShape, ...]:
    """Validate the table against the ICT expression names."""
    out, seen = [], set()
    for label, name, e in named_tables(doc, "shape", where):
        if name in seen:
            raise DataFileError(f"{label}: {name} is listed twice")
        seen.add(name)
        ict = e.get("ict", [])
        if not isinstance(ict, list) or not all(isinstance(x, str) for x in ict):
            raise DataFileError(f"{label}: ict must be a list of ICT shape names")
        unknown = [x for x in ict if x not in ict_names]
        if unknown:
            raise DataFileError(f"{label}: unknown ICT shape(s) {', '.join(unknown)}")
        out.append(ArkitShape(name, tuple(ict)))
    if len(out) != ARKIT_COUNT:
        raise DataFileError(f"{where}: {len(out)} shapes; ARKit has {ARKIT_COUNT}")
    return tuple(out)


@lru_cache(maxsize=2)
def load_arkit_shapes(path: str | None = None) -> tuple[ArkitShape, ...]:
    from ..generic.mesh import load_generic_mesh

    source = Path(path) if path else generic_face_dir() / FILE_NAME
    return parse_arkit_shapes(load_versioned_toml(source), load_generic_mesh().expression_names, source.name)


def arkit_deltas(expression_names: tuple[str, ...], expression_deltas: np.ndarray,
                 shapes: tuple[ArkitShape, ...]) -> tuple[tuple[str, ...], np.ndarray]:
    """The ARKit shapes the ICT model has, as vertex offsets.

    Parameters
    ----------
    expression_names : tuple of str
    expression_deltas : (E, V, 3) float
        ICT expression offsets at weight 1 (mm).
    shapes : tuple of ArkitShape

    Returns
    -------
    names : tuple of str
        The ARKit names with an ICT source, in table order.
    deltas : (K, V, 3) float32
    """
    index = {n: k for k, n in enumerate(expression_names)}
    have = [s for s in shapes if s.ict]
    deltas = np.stack([expression_deltas[[index[x] for x in s.ict]].sum(axis=0) for s in have]).astype(np.float32)
    return tuple(s.name for s in have), deltas
