"""The statistical feature-point model: PCA over the database's FDP sets.

A face is ``mean + P b``; component ``i`` has standard deviation ``sigma_i``
over the database (Rudomin et al. §3.5). The database faces share the generic
face's frame, and the model is fit in it without any alignment: how a face
sits relative to the skull is part of its identity, and unaligned samples stay
inside the span of the ICT identity space, so calibration meets them with
the statistical fit alone. FDP sets in another pose can be rigidly aligned to
the mean before scoring (``align=True``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..calibration.rigid import kabsch
from ..base.errors import DataFileError, StudioError
from ..base.checks import check_sigma
from ..base.threads import one_blas_thread
from .sampling import truncated_normal

#: Fraction of the FDP variance the PCA model keeps (components chosen by it).
PCA_EXPLAINED_VARIANCE = 0.98

MODEL_FORMAT = "face-studio-fdp-model"
MODEL_FORMAT_VERSION = 1


def align_to(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Rigidly align FDP sets onto a reference (Kabsch, no scaling).

    Parameters
    ----------
    points : (84, 3) or (n, 84, 3) float
    reference : (84, 3) float

    Returns
    -------
    Same shape as ``points``.
    """
    p = np.asarray(points, dtype=np.float64)
    batch = p if p.ndim == 3 else p[None]
    out = np.empty_like(batch)
    for k, one in enumerate(batch):
        rot, trans = kabsch(one, reference)
        out[k] = one @ rot.T + trans
    return out if p.ndim == 3 else out[0]


@dataclass(frozen=True, eq=False)
class FDPModel:
    """PCA model of 84-point FDP sets.

    Attributes
    ----------
    ids : tuple of str
        Feature-point ids, row order of ``mean``.
    mean : (84, 3) float
        Mean FDP set, millimetres.
    components : (t, 252) float
        Orthonormal principal directions (rows).
    sigma : (t,) float
        Standard deviation of each component's score, millimetres.
    explained : (t,) float
        Fraction of the total variance each component explains.
    meta : dict
        Provenance (faces, seed, truncation) of the database it was fit on.
    """

    ids: tuple[str, ...]
    mean: np.ndarray
    components: np.ndarray
    sigma: np.ndarray
    explained: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    def reconstruct(self, b: np.ndarray) -> np.ndarray:
        """FDP sets from component scores.

        Parameters
        ----------
        b : (t,) or (n, t) float
            Scores in millimetres (multiply SD units by ``sigma``).

        Returns
        -------
        (84, 3) or (n, 84, 3) float
        """
        b = np.asarray(b, dtype=np.float64)
        if b.shape[-1] != self.n_components:
            raise StudioError(f"scores must have {self.n_components} components, not {b.shape[-1]}")
        # Component by component, in order, elementwise: every set gets the same
        # float operations however many are made at once. A matrix product does
        # not promise that: BLAS chooses its kernels (and so its summation order)
        # by the matrices' sizes, and on some processors face i of a run of 9
        # differed from face i of a run of 3 in the last bit (1e-14 mm).
        rows = b.reshape(-1, b.shape[-1])
        flat = np.zeros((len(rows), self.components.shape[1]))
        for k in range(self.n_components):
            flat += rows[:, k, None] * self.components[k]
        flat += self.mean.reshape(-1)
        return flat.reshape(b.shape[:-1] + self.mean.shape)

    def _check(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-2:] != self.mean.shape:
            raise StudioError(f"FDP sets must have shape ({len(self.ids)}, 3), not {p.shape[-2:]}")
        if not np.isfinite(p).all():
            raise StudioError("FDP coordinates contain NaN or infinite values")
        return p

    def project(self, points: np.ndarray, align: bool = False) -> np.ndarray:
        """Component scores (mm) of FDP sets: (t,) or (n, t).

        ``align=True`` first moves each set rigidly onto the mean (for sets
        not in the generic face's frame).
        """
        p = self._check(points)
        if align:
            p = align_to(p, self.mean)
        d = (p - self.mean).reshape(p.shape[:-2] + (-1,))
        return d @ self.components.T

    def mahalanobis(self, points: np.ndarray, align: bool = False) -> np.ndarray:
        """Mahalanobis distance from the mean face in the model: sqrt(sum (b/sigma)^2)."""
        b = self.project(points, align)
        return np.sqrt(((b / self.sigma) ** 2).sum(axis=-1))

    def residual(self, points: np.ndarray, align: bool = False) -> np.ndarray:
        """RMS distance (mm) of FDP sets from the model's subspace."""
        p = self._check(points)
        if align:
            p = align_to(p, self.mean)
        back = self.reconstruct(self.project(p, align=False))
        return np.sqrt(((p - back) ** 2).sum(axis=-1).mean(axis=-1))

    def random_scores(self, seed: int, index: int, sigma: float) -> np.ndarray:
        """Scores (mm) of random face ``index`` of run ``seed``: each component
        normal with SD ``sigma_i``, truncated at ``±sigma`` SD."""
        return truncated_normal(seed, index, self.n_components, check_sigma(sigma)) * self.sigma

    def random_fdps(self, seed: int, count: int, sigma: float, start: int = 0) -> np.ndarray:
        """FDP sets of random faces ``start .. start + count - 1``: (count, 84, 3)."""
        b = np.stack([self.random_scores(seed, start + i, sigma) for i in range(count)])
        return self.reconstruct(b)

    def save(self, path: str | Path) -> Path:
        """Save as a versioned ``.npz`` model file."""
        from ..base.atomic import atomic_path

        path = Path(path)
        meta = {"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "units": "mm",
                "axes": "+x subject's left, +y up, +z out of the face", "ids": list(self.ids), **self.meta}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez(handle, meta=np.array(json.dumps(meta, sort_keys=True)), mean=self.mean,
                         components=self.components, sigma=self.sigma, explained=self.explained)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "FDPModel":
        """Load a model file written by :meth:`save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: np.array(z[k], dtype=np.float64) for k in ("mean", "components", "sigma", "explained")}
        except FileNotFoundError:
            raise DataFileError(f"model file not found: {path}") from None
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
            raise DataFileError(f"{path.name}: not a Face Studio FDP model ({exc})") from None
        if meta.get("format") != MODEL_FORMAT:
            raise DataFileError(f"{path.name}: not a Face Studio FDP model")
        if meta.get("format_version") != MODEL_FORMAT_VERSION:
            raise DataFileError(f"{path.name}: unknown model format_version {meta.get('format_version')!r}")
        ids = tuple(meta.pop("ids"))
        for key in ("format", "format_version", "units", "axes"):
            meta.pop(key, None)
        t = arrays["components"].shape[0]
        if (arrays["mean"].shape != (len(ids), 3) or arrays["components"].shape != (t, 3 * len(ids))
                or arrays["sigma"].shape != (t,) or arrays["explained"].shape != (t,)):
            raise DataFileError(f"{path.name}: array shapes do not match")
        return cls(ids=ids, meta=meta, **arrays)


def fit_fdp_model(points: np.ndarray, ids: tuple[str, ...], explained: float = PCA_EXPLAINED_VARIANCE,
                  meta: dict | None = None) -> FDPModel:
    """Fit the PCA model.

    Parameters
    ----------
    points : (n, 84, 3) float
        The database's FDP sets (mm).
    ids : tuple of str
    explained : float
        Keep the fewest components explaining at least this fraction of the variance.

    Returns
    -------
    FDPModel
    """
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 3 or x.shape[0] < 2:
        raise StudioError("need at least two FDP sets to fit a model")
    if not 0 < explained <= 1:
        raise StudioError("explained variance must be in (0, 1]")
    mean = x.mean(axis=0)
    flat = (x - mean).reshape(len(x), -1)
    try:
        with one_blas_thread():  # the SVD's last bits depend on the BLAS thread count: one, everywhere
            _, s, vt = np.linalg.svd(flat, full_matrices=False)
    except np.linalg.LinAlgError as exc:
        raise StudioError(f"PCA failed: {exc}") from None
    var = s ** 2 / (len(x) - 1)
    ratio = var / var.sum()
    t = int(np.searchsorted(np.cumsum(ratio), explained - 1e-12) + 1)
    return FDPModel(ids=tuple(ids), mean=mean, components=vt[:t], sigma=np.sqrt(var[:t]),
                    explained=ratio[:t], meta=dict(meta or {}, faces=len(x)))


def cached_fdp_model(points: np.ndarray, ids: tuple[str, ...], meta: dict, inputs_key: str) -> FDPModel:
    """:func:`fit_fdp_model`, read from the cache folder when it was fitted before
    (:mod:`studio.base.cache`). ``inputs_key`` names the points (the database's
    cache key): the same key must mean the same points."""
    import sys

    from ..base.cache import Artifact, artifact_key, load_or_build

    def build() -> dict[str, np.ndarray]:
        m = fit_fdp_model(points, ids, meta=meta)
        return {"mean": m.mean, "components": m.components, "sigma": m.sigma, "explained": m.explained,
                "meta": np.frombuffer(json.dumps(m.meta).encode(), dtype=np.uint8)}  # in its order: files show it

    key = artifact_key("fdp-model", 1, modules=[sys.modules[__name__]],
                       parts=[inputs_key, list(ids), json.dumps(meta, sort_keys=True), PCA_EXPLAINED_VARIANCE])
    a = load_or_build(Artifact("fdp-model", key, build, "the FDP model (PCA)"))
    return FDPModel(ids=tuple(ids), mean=a["mean"], components=a["components"], sigma=a["sigma"],
                    explained=a["explained"], meta=json.loads(bytes(a["meta"]).decode()))
