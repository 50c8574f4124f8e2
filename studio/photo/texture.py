"""Bake a photo into the face's UV layout (the ICT face-skin tile, UV [0, 1]²).

Every texel of the skin is traced to its point on the fitted (posed) head,
projected through the fitted camera and coloured from the photo where that
point faces the camera, is not hidden (a depth buffer of the head's vertices
in the photo) and lies within the face (the jaw outline closed over the
forehead: hair and background stay out). Texels the photo does not see take the colour of
their mirror point on the other side of the face where that one is seen,
and the rest a skin colour estimated from the well-seen face; the three are
blended by how squarely each point faces the camera, so no seam shows.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw
from scipy.ndimage import distance_transform_edt, map_coordinates, maximum_filter
from scipy.spatial import cKDTree

from ..calibration.untangle import triangle_normals
from ..base.errors import StudioError
from ..generic.mesh import GenericMesh
from ..generic.uv_layout import SKIN, UVRaster, raster_of
from .fit import PhotoFit

#: Width and height of the photo texture's skin tile, texels.
PHOTO_TEXTURE_SIZE = 1024
#: A surface point takes the photo's colour fully when its normal is within
#: acos(FULL) of the view direction, not at all below acos(MIN) (grazing
#: angles smear the photo).
PHOTO_TEXTURE_FACING_MIN = 0.25
PHOTO_TEXTURE_FACING_FULL = 0.6
#: A point is hidden when the depth buffer has something this much nearer (mm).
PHOTO_TEXTURE_DEPTH_TOLERANCE_MM = 5.0
#: The forehead (from this many nose lengths above the brows' top) takes the
#: photo only where it looks like the cheeks' skin: within this luminance
#: ratio and this hue difference (sum over r, g, b of the chromaticity
#: differences); twice as far, not at all (a fringe of hair, a hat).
PHOTO_TEXTURE_FOREHEAD_START = 0.05
PHOTO_TEXTURE_SKIN_LUMINANCE_RATIO = 1.5
PHOTO_TEXTURE_SKIN_HUE = 0.15



_prefetched: dict[tuple[int, int], Future] = {}
_prefetch_lock = threading.Lock()


def prefetch(mesh: GenericMesh, size: int = PHOTO_TEXTURE_SIZE) -> None:
    """Start loading what a bake needs (the UV raster, the mirror map) on a thread
    and return at once: about 0.3 s that overlap with the landmark detection and
    the fit (the disk read, checksums and the tree's queries release the
    interpreter lock). The next :func:`uv_raster` of this mesh and size waits for it."""
    key = (id(mesh), int(size))
    with _prefetch_lock:
        if key in _prefetched:
            return
        future: Future = Future()
        _prefetched[key] = future

    def work() -> None:
        try:
            future.set_result((raster_of(mesh, int(size), SKIN), mirror_vertices(mesh)))
        except BaseException as exc:  # noqa: BLE001 - uv_raster makes it again and reports it
            future.set_exception(exc)

    threading.Thread(target=work, name="face-studio-prefetch", daemon=True).start()


def uv_raster(mesh: GenericMesh, size: int = PHOTO_TEXTURE_SIZE) -> UVRaster:
    """The face skin's :func:`~studio.generic.uv_layout.raster_of`, waiting for a :func:`prefetch`."""
    with _prefetch_lock:
        pending = _prefetched.pop((id(mesh), int(size)), None)
    if pending is not None:
        try:
            return pending.result()[0]
        except Exception:  # noqa: BLE001 - made again here, where a failure is raised
            pass
    return raster_of(mesh, int(size), SKIN)


@lru_cache(maxsize=2)
def _mirror_cached(mesh_id: int, mesh: GenericMesh) -> np.ndarray:
    v = mesh.vertices
    return cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))[1]


def mirror_vertices(mesh: GenericMesh) -> np.ndarray:
    """(V,) the generic vertex nearest each vertex's mirror image (x -> -x)."""
    return _mirror_cached(id(mesh), mesh)


def _vertex_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    fn = triangle_normals(v, tris)  # area-weighted
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, tris[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


def _face_region(landmarks: np.ndarray, h: int, w: int) -> np.ndarray:
    """(h, w) 0..1: the face in the photo (the jaw outline closed over the
    forehead), soft at its edge; hair, hats and background stay out."""
    lm = np.asarray(landmarks, dtype=np.float64)
    up = lm[27] - lm[33]  # nose bridge minus nose base: "up" the face, one nose length
    brows = lm[26:16:-1] + 0.5 * up  # the forehead above the brows, subject's left to right
    outline = np.r_[lm[1:16], brows]  # 0 and 16 sit by the ears, often under hair
    mask = Image.new("L", (w, h), 0)
    ImageDraw.Draw(mask).polygon([tuple(p) for p in outline], fill=255)
    inside = np.asarray(mask) > 0
    feather = max(2.0, 0.04 * np.linalg.norm(lm[36] - lm[45]))
    # the distances within the outline's box and a margin of outside pixels only
    # (the nearest outside pixel of an inside one is never farther out): a
    # 1 MP photo's transform took 0.1 s
    out = np.zeros((h, w))
    rows, cols = np.nonzero(inside)
    if not len(rows):
        return out
    r0, c0 = max(rows.min() - 2, 0), max(cols.min() - 2, 0)
    box = (slice(r0, rows.max() + 3), slice(c0, cols.max() + 3))
    out[box] = np.clip(distance_transform_edt(inside[box]) / feather, 0.0, 1.0)
    return out


def _forehead_skin(pixels: np.ndarray, landmarks: np.ndarray, region: np.ndarray) -> np.ndarray:
    """(h, w) 0..1: ``region`` with the forehead kept only where it looks like
    the face's skin, so that a fringe of hair or a hat brim above the brows is
    not baked into the forehead (the mirror side or the skin colour fills it)."""
    lm = np.asarray(landmarks, dtype=np.float64)
    up = lm[27] - lm[33]
    u = up / max(float(np.linalg.norm(up)), 1e-9)
    rows, cols = np.nonzero(region > 0)
    if not len(rows):
        return region
    xy = np.c_[cols, rows].astype(np.float64)
    # "up" is towards -y in the image: height above the brows' top, in nose lengths
    above = (xy @ u - (lm[17:27] @ u).max()) / max(float(np.linalg.norm(up)), 1e-9)
    forehead = above > PHOTO_TEXTURE_FOREHEAD_START
    colour = pixels[rows, cols].astype(np.float64) + 1.0
    # the face's skin: the region below the eyes, above the mouth corners (cheeks and nose)
    cheek = ((xy @ u) < (lm[[36, 45]] @ u).min()) & ((xy @ u) > (lm[[48, 54]] @ u).max())
    if cheek.sum() < 20 or not forehead.any():
        return region
    skin = np.median(colour[cheek], axis=0)
    lum = colour.mean(axis=1)
    dark = np.abs(np.log(lum / skin.mean()))  # hair is usually darker (or lighter) than skin
    hue = np.abs(colour / lum[:, None] - skin / skin.mean()).sum(axis=1)  # or another hue
    unlike = dark / np.log(PHOTO_TEXTURE_SKIN_LUMINANCE_RATIO) + hue / PHOTO_TEXTURE_SKIN_HUE
    keep = 1.0 - np.clip(unlike - 1.0, 0.0, 1.0)  # skin-like: 1; twice as unlike as allowed: 0
    out = region.copy()
    out[rows[forehead], cols[forehead]] *= keep[forehead]
    return out


def _smooth(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3 - 2 * t)


#: Texels a bake looks up on one thread; more are split in two halves looked up at once (numpy
#: and scipy.ndimage release the interpreter lock: 1.6x on 2 cores; each texel is its own
#: computation, so the texture is the same bytes).
PARALLEL_TEXELS = 50_000


def _in_halves(look, corners: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``look(corners, bary)``, its rows computed in two halves on two threads."""
    n = len(bary)
    if n < PARALLEL_TEXELS:
        return look(corners, bary)
    from concurrent.futures import ThreadPoolExecutor

    halves = (slice(0, n // 2), slice(n // 2, n))
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="face-studio-bake") as pool:
        (c0, w0), (c1, w1) = pool.map(lambda h: look(corners[h], bary[h]), halves)
    return np.concatenate([c0, c1]), np.concatenate([w0, w1])


def bake(mesh: GenericMesh, posed: np.ndarray, fit: PhotoFit, pixels: np.ndarray,
         size: int = PHOTO_TEXTURE_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The skin texture from a photo.

    Parameters
    ----------
    mesh : GenericMesh
    posed : (V, 3) float
        The fitted head with its fitted expression, as the photo shows it (mm).
    fit : PhotoFit
        Its camera.
    pixels : (H, W, 3) uint8
        The photo.
    size : int
        Texture width and height.

    Returns
    -------
    texture : (size, size, 3) uint8
        sRGB, row 0 at v = 1 (the image convention of OBJ and glTF).
    seen : (size, size) float
        How much of each texel comes straight from the photo (0..1).
    skin : (3,) float
        The skin colour estimated from the face, sRGB 0..1 (for the rest of the head).
    """
    if pixels.ndim != 3 or pixels.shape[2] != 3:
        raise StudioError("the photo must be RGB")
    r = uv_raster(mesh, size)
    tris = mesh.triangles
    rendered = np.unique(tris[np.isin(mesh.triangle_material,
                                      [mesh.material_index(n) for n in ("M_Face", "M_BackHead")])])
    normals = _vertex_normals(posed, tris)
    towards = fit.rotation[2]  # camera z in model coordinates: towards the viewer
    # depth buffer of the head's vertices in the photo (a cell about 2 mm wide)
    h, w = pixels.shape[:2]
    cell = max(1.0, 2.0 * fit.scale)
    gh, gw = int(h / cell) + 2, int(w / cell) + 2
    vp = fit.project(posed[rendered])
    vz = posed[rendered] @ towards
    gi = np.clip((vp[:, 1] / cell).astype(int), 0, gh - 1) * gw + np.clip((vp[:, 0] / cell).astype(int), 0, gw - 1)
    zbuf = np.full(gh * gw, -np.inf)
    np.maximum.at(zbuf, gi, vz)
    zbuf = zbuf.reshape(gh, gw)
    # cells no vertex fell into take their neighbours' depth (no holes in the buffer)
    zbuf = np.where(np.isfinite(zbuf), zbuf, maximum_filter(zbuf, size=3))
    region = _forehead_skin(pixels, fit.landmarks, _face_region(fit.landmarks, h, w))

    # per vertex once, then interpolated per texel: its image position, depth and
    # facing (exact for the scaled-orthographic camera, whose projection is linear;
    # within a fraction of a pixel for a perspective one over a texel)
    v_uv = fit.project(posed)
    v_z = posed @ towards
    v_facing = normals @ towards
    # one contiguous array per channel: scipy's look-up in a strided channel took twice as long
    channels = [pixels[..., c].astype(np.float32) for c in range(3)]

    def look(corners: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Colour and visibility weight of surface points given by corners x bary."""
        facing = (bary * v_facing[corners]).sum(axis=1)
        weight = _smooth(facing, PHOTO_TEXTURE_FACING_MIN, PHOTO_TEXTURE_FACING_FULL)
        # only the points turned towards the camera can be seen (about half the head)
        front = np.flatnonzero(weight > 0)
        corners, bary = corners[front], bary[front]
        uv = np.einsum("nk,nkd->nd", bary, v_uv[corners])
        z = (bary * v_z[corners]).sum(axis=1)
        ci = np.clip((uv[:, 1] / cell).astype(int), 0, gh - 1)
        cj = np.clip((uv[:, 0] / cell).astype(int), 0, gw - 1)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        unhidden = z >= zbuf[ci, cj] - PHOTO_TEXTURE_DEPTH_TOLERANCE_MM
        weight[front] *= inside * unhidden
        seen = weight[front] > 0  # only these need the photo
        some, at = front[seen], [uv[seen, 1], uv[seen, 0]]
        weight[some] *= map_coordinates(region, at, order=1, mode="constant", cval=0.0)
        colour = np.zeros((len(weight), 3))
        colour[some] = np.stack([map_coordinates(c, at, order=1, mode="nearest") for c in channels], axis=1)
        return colour, weight

    direct, w_direct = _in_halves(look, r.corners, r.bary)
    # the mirror side only where the photo does not see the texel fully
    mirrored = np.zeros_like(direct)
    w_mirror = np.zeros_like(w_direct)
    need = np.flatnonzero(w_direct < 0.999)
    mirrored[need], w_mirror[need] = _in_halves(look, mirror_vertices(mesh)[r.corners[need]], r.bary[need])
    good = w_direct > 0.9
    if good.sum() < 50:
        raise StudioError("the photo shows too little of the face to texture it")
    skin = np.median(direct[good], axis=0)
    colour = w_direct[:, None] * direct + (1 - w_direct[:, None]) * (
        w_mirror[:, None] * mirrored + (1 - w_mirror[:, None]) * skin)
    tex = np.empty((size, size, 3))
    tex[...] = skin
    tex[r.rows, r.cols] = colour
    seen = np.zeros((size, size))
    seen[r.rows, r.cols] = w_direct
    flat = tex.reshape(-1, 3)
    flat[r.ring] = flat[r.ring_source]  # just outside the islands: no seams under filtering
    return np.clip(np.rint(tex), 0, 255).astype(np.uint8), seen, skin / 255.0
