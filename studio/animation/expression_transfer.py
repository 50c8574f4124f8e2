"""Expressions as displacement vectors, transferred to any face.

After Mena-Chalco et al. (§IV): an expression is the displacement field of
an average face showing it, added to another face's neutral mesh. Here the
average face is the ICT model's mean and the fields are its scanned
expression shapes: each basic expression is composed from them through its
FACS action units (``generic_face/expressions.toml`` gives the units of an
expression, ``generic_face/action_units.toml`` the scans of a unit), so the
displacement and the muscle-driven versions of an expression share one
recipe.

A displacement measured on the mean face is scaled to the target face by
its MPEG-4 FAPUs: a feature point moved by a FAP along an axis
(``generic_face/faps.toml``) scales that axis by the FAP's unit (MNS for the
lips and jaw vertically, MW across the mouth, ENS for the brows, IRISD for
the lids, ES across the eyes), the ratios are spread over the skin with
Gaussian weights, and the rigid parts (eyes, teeth) take one scale each so
they are not sheared.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

from ..base.errors import DataFileError, StudioError
from ..generic.fapu import FAPU
from .faps import DIRECTIONS, EXPRESSIONS, FAPDef, load_expression_units

#: The FAPU ratios known at the feature points spread over the skin with
#: Gaussian weights of this SD (mm): about the spacing of the points, so a
#: vertex takes the scale of the features around it.
TRANSFER_SPREAD_MM = 12.0
#: Weight, against one feature point at distance 0, of the face's overall
#: scale (geometric mean of its ES, ENS, MNS and MW ratios): far from every
#: feature point (neck, scalp) displacements take that scale.
TRANSFER_GLOBAL_WEIGHT = 0.05
#: Largest weight of one expression in a mix: beyond the scanned extreme
#: (weight 1) the ICT shapes extrapolate into implausible faces.
EXPRESSION_MAX_WEIGHT = 1.0

#: FAPUs that scale a distance (AU, the angle unit, does not).
DISTANCE_UNITS = ("IRISD", "ES", "ENS", "MNS", "MW")
#: The FAPUs whose ratios make a face's overall scale (IRISD is left out: the
#: iris gap is a few millimetres and noisy).
OVERALL_UNITS = ("ES", "ENS", "MNS", "MW")


def expression_scan_weights(units: Mapping[int, Mapping[str, float]], scans_of_unit: Mapping[str, tuple[str, ...]],
                            scan_names: tuple[str, ...]) -> np.ndarray:
    """ICT expression-shape weights of the six basic expressions.

    Parameters
    ----------
    units : dict
        Expression number (1-6) -> action-unit weights.
    scans_of_unit : dict
        Action unit -> the ICT shapes that measure it (each at weight 1).
    scan_names : tuple of str
        The ICT expression names, in the order of the shapes.

    Returns
    -------
    (6, E) float
        Row k is expression k + 1 (joy ... surprise, MPEG-4 order).
    """
    index = {n: k for k, n in enumerate(scan_names)}
    out = np.zeros((len(EXPRESSIONS), len(scan_names)))
    for number, mix in units.items():
        for au, w in mix.items():
            if au not in scans_of_unit:
                raise DataFileError(f"expressions.toml: expression {number} uses {au}, "
                                    f"which action_units.toml does not measure")
            for scan in scans_of_unit[au]:
                out[number - 1, index[scan]] += w
    return out


def load_expression_scan_weights(scan_names: tuple[str, ...]) -> np.ndarray:
    """:func:`expression_scan_weights` of the studio's tables."""
    from .fit import load_action_units

    scans = {u.au: u.scans for u in load_action_units()}
    return expression_scan_weights(load_expression_units(), scans, scan_names)


def check_mix(weights: Mapping) -> dict[str, float]:
    """Validate an expression mix: names of basic expressions, weights 0..1.

    Raises
    ------
    StudioError
        Naming the expression or the weight at fault.
    """
    if not isinstance(weights, Mapping):
        raise StudioError("expression mix must map expression names to weights")
    out = {}
    for name, w in weights.items():
        key = str(name).strip().lower()
        if key not in EXPRESSIONS:
            raise StudioError(f"unknown expression {name!r}; choose from {', '.join(EXPRESSIONS)}")
        if key in out:
            raise StudioError(f"expression {key} is given twice")
        try:
            value = float(w)
        except (TypeError, ValueError):
            raise StudioError(f"weight of {key} must be a number 0..{EXPRESSION_MAX_WEIGHT:g}, not {w!r}") from None
        if not np.isfinite(value) or not 0.0 <= value <= EXPRESSION_MAX_WEIGHT:
            raise StudioError(f"weight of {key} must be 0..{EXPRESSION_MAX_WEIGHT:g} "
                              f"(1 = the scanned extreme), not {w!r}")
        out[key] = value
    return out


_ITEM = re.compile(r"^\s*([A-Za-z_]+)\s*[=:]\s*(\S+)\s*$")


def parse_mix(items: Iterable[str]) -> dict[str, float]:
    """A mix from ``name=weight`` words (``joy=0.6 surprise=0.3``), validated."""
    raw = {}
    for item in items:
        m = _ITEM.match(str(item))
        if not m:
            raise StudioError(f"expression weight {item!r} does not parse; write name=weight, e.g. joy=0.6")
        key = m.group(1).lower()
        if key in raw:
            raise StudioError(f"expression {key} is given twice")
        raw[key] = m.group(2)
    if not raw:
        raise StudioError(f"give at least one expression weight, e.g. joy=0.6 ({', '.join(EXPRESSIONS)})")
    return check_mix(raw)


def mix_vector(weights: Mapping[str, float]) -> np.ndarray:
    """(6,) expression weights in MPEG-4 order from a validated mix."""
    return np.array([weights.get(name, 0.0) for name in EXPRESSIONS])


def axis_units(faps: Iterable[FAPDef], fdp_index) -> dict[tuple[int, int], str]:
    """Which FAPU scales each feature point's motion along each axis.

    Parameters
    ----------
    faps : FAPDef
        The low-level FAPs; those in a distance unit along x, y or z count.
    fdp_index : callable
        Feature-point id -> row (0-based).

    Returns
    -------
    dict
        (row, axis) -> unit; the first FAP listed wins where several move a
        point along one axis.
    """
    out: dict[tuple[int, int], str] = {}
    for f in faps:
        axis = DIRECTIONS[f.direction][0]
        if axis is None or f.unit not in DISTANCE_UNITS:
            continue
        for p in f.points:
            out.setdefault((fdp_index(p), axis), f.unit)
    return out


def fapu_ratios(face: FAPU, reference: FAPU, units: Mapping[tuple[int, int], str], n_points: int
                ) -> tuple[np.ndarray, float]:
    """Per feature point and axis, the face's FAPU over the reference's.

    Returns
    -------
    ratios : (n_points, 3) float
        The ratio of the unit that scales that point along that axis; the
        overall ratio where no FAP moves it so.
    overall : float
        Geometric mean of the :data:`OVERALL_UNITS` ratios.
    """
    f, r = face.to_dict(), reference.to_dict()
    ratio = {u: f[u + "0"] / r[u + "0"] for u in DISTANCE_UNITS}
    overall = float(np.exp(np.mean([np.log(ratio[u]) for u in OVERALL_UNITS])))
    out = np.full((n_points, 3), overall)
    for (row, axis), unit in units.items():
        out[row, axis] = ratio[unit]
    return out, overall


def scale_field(vertices: np.ndarray, points: np.ndarray, ratios: np.ndarray, overall: float,
                rigid: Iterable[np.ndarray] = (), spread: float = TRANSFER_SPREAD_MM,
                overall_weight: float = TRANSFER_GLOBAL_WEIGHT) -> np.ndarray:
    """Per-vertex, per-axis scale of displacements.

    Parameters
    ----------
    vertices : (V, 3) float
        The target face's neutral mesh (mm).
    points : (P, 3) float
        Its feature points (mm).
    ratios : (P, 3) float
        Scale at each feature point per axis (:func:`fapu_ratios`).
    overall : float
        Scale far from every feature point.
    rigid : iterable of (n,) int
        Vertex sets that take one scale per axis (their mean).

    Returns
    -------
    (V, 3) float
    """
    d2 = ((vertices[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    w = np.exp(-0.5 * d2 / spread ** 2)
    total = w.sum(axis=1, keepdims=True) + overall_weight
    field = (w @ ratios + overall_weight * overall) / total
    for idx in rigid:
        field[idx] = field[idx].mean(axis=0)
    return field


@dataclass(frozen=True, eq=False)
class ExpressionTransfer:
    """Displacement fields of the mean face, ready to add to one face.

    Attributes
    ----------
    field : (V, 3) float
        Per-vertex, per-axis FAPU scale (:func:`scale_field`).
    rotation : (3, 3) float
        Model frame to the face's frame (the calibration's).
    """

    field: np.ndarray
    rotation: np.ndarray

    def apply(self, deltas: np.ndarray) -> np.ndarray:
        """Mean-face displacements (``(..., V, 3)`` mm, model frame) in the face's frame and scale."""
        return (np.asarray(deltas) @ self.rotation.T) * self.field


def compose(scan_weights: np.ndarray, mix: np.ndarray, scan_deltas: np.ndarray) -> np.ndarray:
    """(V, 3) displacement of an expression mix on the mean face.

    Parameters
    ----------
    scan_weights : (6, E) float
        From :func:`expression_scan_weights`.
    mix : (6,) float
        Weight of each basic expression.
    scan_deltas : (E, V, 3) float
        The ICT expression shapes at weight 1 (mm).
    """
    w = np.asarray(mix, dtype=np.float64) @ scan_weights
    used = np.flatnonzero(w)
    if not len(used):
        return np.zeros(scan_deltas.shape[1:])
    return np.tensordot(w[used], scan_deltas[used].astype(np.float64), axes=1)
