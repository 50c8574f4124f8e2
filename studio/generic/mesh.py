"""The vendored ICT Face Model Light as the studio's generic face.

The archive ``generic_face/ict_face_model_light.npz`` is kept byte-identical to
the ICT release (see ``generic_face/PROVENANCE.md``). It is in centimetres; the
studio works in millimetres, so lengths are scaled by 10 on loading.
"""

from __future__ import annotations

import hashlib
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from ..base.constants import MM_PER_CM
from ..base.errors import DataFileError
from ..base.paths import generic_face_dir

#: File name of the vendored archive inside ``generic_face/``.
ARCHIVE_NAME = "ict_face_model_light.npz"

_REQUIRED = (
    "vertices", "faces", "uvs", "face_uvs", "face_material", "materials",
    "identity_names", "identity_deltas", "expression_names", "expression_deltas",
    "landmarks_multipie68", "group_names", "group_ranges",
)


@dataclass(frozen=True, eq=False)
class GenericMesh:
    """The generic head and its linear identity/expression spaces.

    Attributes
    ----------
    vertices : (V, 3) float64
        Neutral mean head, millimetres; +x is the subject's left, +y up,
        +z out of the face.
    faces : (F, 4) int32
        Polygons (quads; column 3 is -1 for triangles), 0-based.
    uvs : (U, 2) float32
        Texture coordinates.
    face_uvs : (F, 4) int32
        Per-corner index into ``uvs`` (-1 like ``faces``).
    face_material : (F,) int8
        Index into ``materials`` per polygon.
    materials : tuple of str
        Material names of the ICT release.
    groups : dict of str to (int, int)
        Named sub-meshes as half-open vertex ranges ``[start, stop)``.
    identity_deltas : (M, V, 3) float32
        Identity modes in millimetres; ``w_i ~ N(0, 1)``.
    expression_names : tuple of str
        ARKit-style expression names.
    landmarks68 : (68,) int64
        Vertex indices of the 68 Multi-PIE/iBUG landmarks.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    face_uvs: np.ndarray
    face_material: np.ndarray
    materials: tuple[str, ...]
    groups: dict[str, tuple[int, int]]
    identity_deltas: np.ndarray
    expression_names: tuple[str, ...]
    landmarks68: np.ndarray
    source: Path = field(repr=False)
    #: the archive's expression offsets as read (cm), when the loader has them at hand
    expression_offsets_cm: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def n_vertices(self) -> int:
        """Number of vertices V."""
        return int(self.vertices.shape[0])

    @property
    def n_modes(self) -> int:
        """Number of identity modes M."""
        return int(self.identity_deltas.shape[0])

    @cached_property
    def identity_matrix(self) -> np.ndarray:
        """(M, 3V) float32 identity modes, flattened for ``w @ matrix``."""
        return np.ascontiguousarray(self.identity_deltas.reshape(self.n_modes, -1))

    @cached_property
    def expression_deltas(self) -> np.ndarray:
        """(E, V, 3) float32 expression offsets at weight 1, millimetres (converted on first use)."""
        raw = self.expression_offsets_cm
        if raw is None:
            with np.load(self.source, allow_pickle=False) as archive:
                raw = archive["expression_deltas"]
        return (raw * np.float32(MM_PER_CM)).astype(np.float32)

    @cached_property
    def triangles(self) -> np.ndarray:
        """(T, 3) int64 triangulation of ``faces`` (quads split along 0-2)."""
        return _triangulate(self.faces)[0]

    @cached_property
    def triangle_uvs(self) -> np.ndarray:
        """(T, 3) int64 index into ``uvs`` per triangle corner, ``triangles``' order."""
        fu = self.face_uvs.astype(np.int64)
        quad = self.faces[:, 3] >= 0
        uv_tris = np.concatenate([fu[:, [0, 1, 2]], fu[quad][:, [0, 2, 3]]])
        origin = np.concatenate([np.arange(len(fu)), np.nonzero(quad)[0]])
        return uv_tris[np.argsort(origin, kind="stable")]

    @cached_property
    def triangle_polygon(self) -> np.ndarray:
        """(T,) int64 index of the polygon each triangle comes from."""
        return _triangulate(self.faces)[1]

    @cached_property
    def triangle_material(self) -> np.ndarray:
        """(T,) int64 material index per triangle."""
        return self.face_material[self.triangle_polygon].astype(np.int64)

    def group_slice(self, name: str) -> slice:
        """The vertex slice of a named group."""
        try:
            start, stop = self.groups[name]
        except KeyError:
            raise DataFileError(f"unknown vertex group {name!r}") from None
        return slice(start, stop)

    def group_indices(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        """Sorted vertex indices of the union of named groups (at least one)."""
        missing = [str(n) for n in names if not isinstance(n, str) or n not in self.groups]
        if missing:
            raise DataFileError(f"unknown vertex group(s): {', '.join(missing)}")
        if not names:
            raise DataFileError("no vertex groups named")
        return np.unique(np.concatenate([np.arange(*self.groups[n]) for n in names]))

    def material_index(self, name: str) -> int:
        """Index of a material by name."""
        try:
            return self.materials.index(name)
        except ValueError:
            raise DataFileError(f"unknown material {name!r}") from None

    def identity_vertices(self, coefficients: np.ndarray) -> np.ndarray:
        """Dense head for identity coefficients.

        Parameters
        ----------
        coefficients : (M,) or (n, M) float
            Identity weights (population SD units).

        Returns
        -------
        (V, 3) or (n, V, 3) float64
            ``vertices + sum_i w_i * identity_deltas[i]`` in millimetres.
        """
        w = np.asarray(coefficients, dtype=np.float32)
        offsets = (w @ self.identity_matrix).astype(np.float64)
        return self.vertices + offsets.reshape(w.shape[:-1] + (self.n_vertices, 3))


def _triangulate(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    quad = faces[:, 3] >= 0
    first = faces[:, [0, 1, 2]]
    second = faces[quad][:, [0, 2, 3]]
    tris = np.concatenate([first, second]).astype(np.int64)
    origin = np.concatenate([np.arange(len(faces)), np.nonzero(quad)[0]])
    # Keep the two halves of a quad next to each other: stable, predictable order.
    order = np.argsort(origin, kind="stable")
    return tris[order], origin[order]


def archive_path() -> Path:
    """Path of the vendored ICT archive."""
    return generic_face_dir() / ARCHIVE_NAME


def archive_sha256(path: Path | None = None) -> str:
    """SHA-256 of the vendored archive (checked against PROVENANCE.md by the tests)."""
    digest = hashlib.sha256()
    with open(path or archive_path(), "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


#: What reading a damaged .npz can raise (zip headers, compression, .npy headers, sizes).
_DAMAGED = (OSError, ValueError, EOFError, KeyError, OverflowError, MemoryError, NotImplementedError,
            RuntimeError, struct.error, zipfile.BadZipFile, zlib.error)


def _check_archive(a: dict[str, np.ndarray], name: str) -> None:
    """Shapes, types, finiteness and index ranges of the archive's arrays (a
    damaged or foreign archive fails here, with the array named)."""

    def fail(what: str) -> None:
        raise DataFileError(f"{name}: {what}")

    def numeric(key: str, ndim: int, integer: bool = False) -> np.ndarray:
        arr = a[key]
        kind = "iu" if integer else "fiu"
        if arr.dtype.kind not in kind or arr.ndim != ndim:
            fail(f"'{key}' must be a {ndim}-D {'integer' if integer else 'number'} array, "
                 f"not {arr.ndim}-D {arr.dtype}")
        if not integer and not np.isfinite(arr).all():
            fail(f"'{key}' has NaN or infinite values")
        return arr

    def in_range(key: str, arr: np.ndarray, low: int, high: int) -> None:
        if arr.size and (arr.min() < low or arr.max() >= high):
            fail(f"'{key}' has indices outside {low}..{high - 1}")

    v = numeric("vertices", 2)
    if v.shape[1:] != (3,) or not len(v):
        fail(f"'vertices' must be (V, 3), not {v.shape}")
    n = len(v)
    faces, face_uvs = numeric("faces", 2, True), numeric("face_uvs", 2, True)
    if faces.shape[1:] != (4,) or faces.shape != face_uvs.shape:
        fail(f"'faces' and 'face_uvs' must both be (F, 4), not {faces.shape} and {face_uvs.shape}")
    in_range("faces", faces, -1, n)
    if (faces[:, :3] < 0).any():
        fail("'faces' has a face with fewer than three corners")
    uvs = numeric("uvs", 2)
    if uvs.shape[1:] != (2,):
        fail(f"'uvs' must be (n, 2), not {uvs.shape}")
    in_range("face_uvs", face_uvs, -1, len(uvs))
    for key in ("materials", "group_names", "expression_names", "identity_names"):
        if a[key].dtype.kind not in "US" or a[key].ndim != 1:
            fail(f"'{key}' must be a list of names")
    material = numeric("face_material", 1, True)
    if len(material) != len(faces):
        fail(f"'face_material' has {len(material)} entries for {len(faces)} faces")
    in_range("face_material", material, 0, len(a["materials"]))
    ranges = numeric("group_ranges", 2, True)
    if ranges.shape != (len(a["group_names"]), 2) or (ranges[:, 0] > ranges[:, 1]).any():
        fail("'group_ranges' must be one inclusive (first, last) pair per group name")
    in_range("group_ranges", ranges, 0, n)
    deltas = numeric("identity_deltas", 3)
    if deltas.shape[1:] != (n, 3):
        fail(f"'identity_deltas' must be (modes, {n}, 3), not {deltas.shape}")
    landmarks = numeric("landmarks_multipie68", 1, True)
    if landmarks.shape != (68,):
        fail(f"'landmarks_multipie68' must hold 68 vertex indices, not {landmarks.shape}")
    in_range("landmarks_multipie68", landmarks, 0, n)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (V, 3) float
    triangles : (T, 3) int
    n_vertices : int

    Returns
    -------
    (V, 3) float
        Zero for vertices on no triangle.
    """
    a, b, c = vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]
    n = np.cross(b - a, c - a)
    out = np.zeros((n_vertices, 3))
    for k in range(3):
        out[:, k] = np.bincount(triangles.ravel(), weights=np.repeat(n[:, k], 3), minlength=n_vertices)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


@lru_cache(maxsize=2)
def load_generic_mesh(path: str | None = None) -> GenericMesh:
    """Load (once) the generic head from the vendored ICT archive.

    Parameters
    ----------
    path : str, optional
        Another archive with the same layout; default the vendored one.

    Returns
    -------
    GenericMesh
    """
    source = Path(path) if path else archive_path()
    a = _archive_arrays(source) if path is None else _read_archive(source)
    _check_archive(a, source.name)
    scale = np.float32(MM_PER_CM)
    groups = {
        str(n): (int(lo), int(hi) + 1)  # the archive's ranges are inclusive
        for n, (lo, hi) in zip(a["group_names"], a["group_ranges"])
    }
    mesh = GenericMesh(
        vertices=a["vertices"].astype(np.float64) * MM_PER_CM,
        faces=a["faces"].astype(np.int32),
        uvs=a["uvs"].astype(np.float32),
        face_uvs=a["face_uvs"].astype(np.int32),
        face_material=a["face_material"].astype(np.int8),
        materials=tuple(str(m) for m in a["materials"]),
        groups=groups,
        identity_deltas=a["identity_deltas"].astype(np.float32) * scale,
        expression_names=tuple(str(n) for n in a["expression_names"]),
        landmarks68=a["landmarks_multipie68"].astype(np.int64),
        source=source,
        expression_offsets_cm=a["expression_deltas"],
    )
    for arr in (mesh.vertices, mesh.identity_deltas):
        arr.setflags(write=False)
    return mesh


def _read_archive(source: Path) -> dict[str, np.ndarray]:
    """The archive's required arrays, read and checked for damage (not for layout)."""
    try:
        handle = open(source, "rb")
    except FileNotFoundError:
        raise DataFileError(f"generic face archive not found: {source}") from None
    except OSError as exc:
        raise DataFileError(f"cannot read generic face archive {source.name}: {exc.strerror or exc}") from None
    # the file is ours to close, whatever np.load makes of it
    with handle:
        try:
            archive = np.load(handle, allow_pickle=False)
        except _DAMAGED as exc:
            raise DataFileError(f"cannot read generic face archive {source.name}: {exc}") from None
        if not hasattr(archive, "files"):
            raise DataFileError(f"{source.name}: not an .npz archive of arrays")
        try:
            with archive:
                missing = [k for k in _REQUIRED if k not in archive.files]
                if missing:
                    raise DataFileError(f"{source.name}: missing arrays {', '.join(missing)}")
                a = {k: archive[k] for k in _REQUIRED}
        except _DAMAGED as exc:
            raise DataFileError(f"{source.name}: a damaged array ({type(exc).__name__}: {exc})") from None
    return a


def _archive_arrays(source: Path) -> dict[str, np.ndarray]:
    """The vendored archive's arrays, through the disk cache of built models
    (:mod:`studio.base.cache`): stored uncompressed, they load in a tenth of
    the time the archive takes to inflate (0.32 s), keyed by the archive's bytes."""
    import sys

    from ..base.cache import Artifact, artifact_key, load_or_build

    try:
        key = artifact_key("generic-mesh", 1, [source], [sys.modules[__name__]], [list(_REQUIRED)])
    except OSError:  # missing or unreadable: reading it says so, in the archive's own words
        return _read_archive(source)
    return load_or_build(Artifact("generic-mesh", key, lambda: _read_archive(source),
                                  "an uncompressed copy of the generic face"))
