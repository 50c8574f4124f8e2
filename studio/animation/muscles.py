"""Waters-style muscles as data (``generic_face/muscles.toml``) and their
displacement fields.

The fields are pure functions of the rest geometry: arrays in, arrays out,
vectorised over vertices. A muscle's displacement is linear in its
contraction, which the rig exploits (one basis field per muscle).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..base.errors import DataFileError
from ..generic.feature_points import FeaturePointSet, load_feature_points
from ..base import datafile
from ..base.datafile import DataFormat, check_keys, entry_where, file_label, load_versioned_toml, require
from ..base.paths import generic_face_dir

FILE_NAME = "muscles.toml"
ACTUATORS_FILE = "actuators.toml"
TYPES = ("linear", "sphincter", "inflation")
ACTUATOR_REGIONS = ("skin", "tongue")
HALVES = ("both", "upper", "lower")
REGIONS = ("upper", "lower", "all")

#: An attachment point: a blend of feature points plus an offset.
_ANCHOR = datafile.table("points", "weights", "offset_mm")
#: Keys of every muscle, then those of linear muscles and of round ones
#: (sphincters, inflations): a key of the other type is refused too.
_COMMON_KEYS = ("name", "type", "mirror", "region", "pull_mm", "stiffness", "note")
_LINEAR_KEYS = _COMMON_KEYS + ("tail", "head", "zone_deg", "falloff_start", "falloff_end", "rise_from", "slide")
_ROUND_KEYS = _COMMON_KEYS + ("centre", "half", "radius_x_mm", "radius_y_mm", "protrude_mm")
#: The kind of ``generic_face/muscles.toml``.
FORMAT = DataFormat("face-studio-muscles", 1, "the generic face's muscles", datafile.table(
    muscle=datafile.entries("name", *_LINEAR_KEYS[1:], *_ROUND_KEYS[len(_COMMON_KEYS):],
                            tail=_ANCHOR, head=_ANCHOR, centre=_ANCHOR)))
#: The kind of ``generic_face/actuators.toml``.
ACTUATORS_FORMAT = DataFormat("face-studio-actuators", 1, "the generic face's non-muscle actuators", datafile.table(
    actuator=datafile.entries("name", "type", "mirror", "direction", "radius_mm", "pull_mm", "region", "note",
                              centre=_ANCHOR)))


@dataclass(frozen=True)
class Anchor:
    """A point defined by feature points: ``sum w_k p_k + scale * offset``."""

    rows: tuple[int, ...]
    weights: tuple[float, ...]
    offset_mm: tuple[float, float, float]

    def locate(self, fdp_positions: np.ndarray, scale: float) -> np.ndarray:
        """Position on a face (its (84, 3) feature points, its size scale)."""
        p = np.asarray(self.weights) @ fdp_positions[list(self.rows)]
        return p + scale * np.asarray(self.offset_mm)


@dataclass(frozen=True)
class Muscle:
    """One muscle (see the file's header for the meaning of each field)."""

    name: str
    type: str
    region: str
    pull_mm: float
    stiffness: float
    tail: Anchor | None = None
    head: Anchor | None = None
    zone_deg: float = 30.0
    falloff_start: float = 0.9
    falloff_end: float = 1.3
    rise_from: float = 0.0
    slide: float = 1.0
    centre: Anchor | None = None
    half: str = "both"
    radius_x_mm: float = 0.0
    radius_y_mm: float = 0.0
    protrude_mm: float = 0.0
    direction: tuple[float, float, float] | None = None
    note: str = ""

    @property
    def bounds(self) -> tuple[float, float]:
        """Allowed activation: muscles only contract (0..1), shifts go both ways."""
        return (-1.0, 1.0) if self.type == "shift" else (0.0, 1.0)


def _anchor(table, fdps: FeaturePointSet, where: str, mirror: bool) -> Anchor:
    if not isinstance(table, dict):
        raise DataFileError(f"{where}: an attachment is a table with 'points'")
    points = require(table, "points", list, where)
    weights = table.get("weights", [1.0 / len(points)] * len(points) if points else [])
    offset = table.get("offset_mm", [0.0, 0.0, 0.0])
    if not points or not isinstance(weights, list) or len(weights) != len(points):
        raise DataFileError(f"{where}: 'points' and 'weights' must be non-empty lists of equal length")
    if any(isinstance(w, bool) or not isinstance(w, (int, float)) or not abs(w) <= 1e6 for w in weights):
        raise DataFileError(f"{where}: weights must be finite numbers")
    if abs(sum(weights) - 1.0) > 1e-9:
        raise DataFileError(f"{where}: weights sum to {sum(weights):g}, not 1")
    if not isinstance(offset, list) or len(offset) != 3 \
            or not all(not isinstance(x, bool) and isinstance(x, (int, float)) and abs(x) <= 1e6 for x in offset):
        raise DataFileError(f"{where}: offset_mm must be three finite numbers")
    rows = []
    for pid in points:
        try:
            row = fdps.index(str(pid))
        except DataFileError:
            raise DataFileError(f"{where}: unknown feature point {pid!r}") from None
        if mirror:
            row = _mirror_row(row, fdps)
        rows.append(row)
    off = (-float(offset[0]), float(offset[1]), float(offset[2])) if mirror else tuple(map(float, offset))
    return Anchor(tuple(rows), tuple(map(float, weights)), off)


def _mirror_row(row: int, fdps: FeaturePointSet) -> int:
    for left, right in fdps.mirror_pairs:
        if row == left:
            return right
        if row == right:
            return left
    return row  # a midline point is its own mirror image


def _number(entry, key, where, default=None, lo=None, hi=None) -> float:
    if key not in entry and default is not None:
        return float(default)
    value = float(require(entry, key, (int, float), where))
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise DataFileError(f"{where}: '{key}' = {value:g} outside {lo}..{hi}")
    return value


def parse_muscles(doc: dict, fdps: FeaturePointSet,
                  where: str = f"generic_face/{FILE_NAME}") -> tuple[Muscle, ...]:
    """Validate a parsed muscle document; mirrored muscles get left and right copies."""
    entries = doc.get("muscle")
    if not isinstance(entries, list) or not entries:
        raise DataFileError(f"{where}: no [[muscle]] tables")
    out: list[Muscle] = []
    for k, entry in enumerate(entries):
        label = f"{where}: muscle #{k + 1}"
        name = require(entry, "name", str, label)
        label = f"{where}: muscle {name}"
        kind = require(entry, "type", str, label)
        if kind not in TYPES:
            raise DataFileError(f"{label}: type must be one of {', '.join(TYPES)}")
        # the file's keys are all known to some muscle type; each type reads only its own
        check_keys(entry, _LINEAR_KEYS if kind == "linear" else _ROUND_KEYS, entry_where(where, "muscle", name),
                   f"unknown key for a {kind} muscle")
        region = entry.get("region", "all")
        if region not in REGIONS:
            raise DataFileError(f"{label}: region must be one of {', '.join(REGIONS)}")
        mirror = bool(entry.get("mirror", False))
        sides = (("_left", False), ("_right", True)) if mirror else (("", False),)
        for suffix, flip in sides:
            common = dict(name=name + suffix, type=kind, region=region,
                          pull_mm=_number(entry, "pull_mm", label, lo=0, hi=50),
                          stiffness=_number(entry, "stiffness", label, default=1.0, lo=0, hi=1),
                          note=str(entry.get("note", "")))
            if kind == "linear":
                m = Muscle(**common,
                           tail=_anchor(entry.get("tail"), fdps, f"{label} tail", flip),
                           head=_anchor(entry.get("head"), fdps, f"{label} head", flip),
                           zone_deg=_number(entry, "zone_deg", label, lo=1, hi=89),
                           falloff_start=_number(entry, "falloff_start", label, lo=0.05, hi=5),
                           falloff_end=_number(entry, "falloff_end", label, lo=0.1, hi=6),
                           rise_from=_number(entry, "rise_from", label, default=0.0, lo=0, hi=0.99),
                           slide=_number(entry, "slide", label, default=1.0, lo=0, hi=1))
                if m.falloff_end <= m.falloff_start:
                    raise DataFileError(f"{label}: falloff_end must exceed falloff_start")
            else:
                half = entry.get("half", "both")
                if half not in HALVES:
                    raise DataFileError(f"{label}: half must be one of {', '.join(HALVES)}")
                m = Muscle(**common,
                           centre=_anchor(entry.get("centre"), fdps, f"{label} centre", flip),
                           radius_x_mm=_number(entry, "radius_x_mm", label, lo=1, hi=200),
                           radius_y_mm=_number(entry, "radius_y_mm", label, default=entry.get("radius_x_mm", 1),
                                               lo=1, hi=200),
                           protrude_mm=_number(entry, "protrude_mm", label, default=0.0, lo=-50, hi=50),
                           half=half)
            out.append(m)
    names = [m.name for m in out]
    if len(set(names)) != len(names):
        raise DataFileError(f"{where}: muscle names are not unique")
    return tuple(out)


@lru_cache(maxsize=2)
def load_muscles(path: str | None = None) -> tuple[Muscle, ...]:
    """The muscles of ``generic_face/muscles.toml`` (mirrored ones as _left/_right)."""
    source = Path(path) if path else generic_face_dir() / FILE_NAME
    return parse_muscles(load_versioned_toml(source, FORMAT), load_feature_points(), file_label(source))


def _tangent(direction: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit directions projected onto the tangent planes (skin slides over bone)."""
    t = direction - np.sum(direction * normals, axis=1, keepdims=True) * normals
    n = np.linalg.norm(t, axis=1, keepdims=True)
    return np.where(n > 1e-9, t / np.maximum(n, 1e-12), 0.0)


def linear_field(points: np.ndarray, normals: np.ndarray, tail: np.ndarray, head: np.ndarray,
                 zone_deg: float, falloff_start: float, falloff_end: float, pull_mm: float,
                 rise_from: float = 0.0, slide: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of a Waters linear muscle at full contraction.

    Parameters
    ----------
    points, normals : (n, 3) float
        Rest positions and unit normals of skin vertices.
    tail, head : (3,) float
        Bony origin and skin insertion.
    zone_deg : float
        Half-angle of the zone of influence around the tail -> head axis.
    falloff_start, falloff_end : float
        Radial falloff bounds, in muscle lengths from the tail.
    pull_mm : float
        Largest displacement.
    rise_from : float
        Fraction of ``falloff_start`` below which skin near the bone does not
        move (the influence rises from there to full at ``falloff_start``).
    slide : float
        1: the pull is along the skin surface; 0: straight at the tail (Waters).

    Returns
    -------
    displacement : (n, 3) float
    strength : (n,) float
        The 0..1 influence (angular x radial factor).
    """
    axis = head - tail
    length = float(np.linalg.norm(axis))
    axis = axis / length
    rel = points - tail
    dist = np.linalg.norm(rel, axis=1)
    cos_a = (rel @ axis) / np.maximum(dist, 1e-9)
    cos_z = np.cos(np.radians(zone_deg))
    angular = np.clip((cos_a - cos_z) / (1.0 - cos_z), 0.0, 1.0)
    angular = np.sin(0.5 * np.pi * angular)  # smooth at the zone's edge
    rs, rf = falloff_start * length, falloff_end * length
    r0 = rise_from * rs
    rising = np.clip((dist - r0) / max(rs - r0, 1e-9), 0.0, 1.0)
    radial = np.where(dist < rs, np.sin(0.5 * np.pi * rising),
                      np.cos(0.5 * np.pi * np.clip((dist - rs) / (rf - rs), 0.0, 1.0)))
    radial = np.where(dist > rf, 0.0, radial)
    strength = angular * radial
    straight = -rel / np.maximum(dist, 1e-9)[:, None]
    direction = slide * _tangent(straight, normals) + (1.0 - slide) * straight
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    return pull_mm * strength[:, None] * direction, strength


def sphincter_field(points: np.ndarray, normals: np.ndarray, centre: np.ndarray, radius_x: float,
                    radius_y: float, pull_mm: float, protrude_mm: float, half: str = "both"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of an elliptical sphincter at full contraction.

    Skin inside the ellipse (in the frontal x-y plane around ``centre``) moves
    towards the centre, most at mid-radius, and forward by ``protrude_mm``
    times the same cosine falloff. ``half`` restricts it to the part above
    or below the centre (blended over 10 % of the vertical radius).

    Returns
    -------
    displacement : (n, 3) float
    strength : (n,) float
    """
    rel = points - centre
    rho = np.sqrt((rel[:, 0] / radius_x) ** 2 + (rel[:, 1] / radius_y) ** 2)
    inside = rho < 1.0
    strength = np.where(inside, np.cos(0.5 * np.pi * np.clip(rho, 0, 1)), 0.0)
    # towards the centre in the frontal plane, scaled to reach zero at the centre
    inward = -np.c_[rel[:, 0] / radius_x, rel[:, 1] / radius_y, np.zeros(len(points))]
    inward[:, 0] *= radius_x
    inward[:, 1] *= radius_y
    radial = np.sin(np.pi * np.clip(rho, 0, 1))  # 0 at the centre and the rim, 1 half-way
    planar = _tangent(inward, normals) * (pull_mm * radial * inside)[:, None]
    forward = np.zeros_like(points)
    forward[:, 2] = protrude_mm * strength
    out = planar + forward
    if half != "both":
        t = np.clip(0.5 + rel[:, 1] / (0.2 * radius_y), 0.0, 1.0)
        t = t * t * (3 - 2 * t)
        mask = t if half == "upper" else 1.0 - t
        out, strength = out * mask[:, None], strength * mask
    return out, strength


def inflation_field(points: np.ndarray, normals: np.ndarray, centre: np.ndarray, radius: float,
                    pull_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Outward bulge (air in the cheek, not a muscle): along the normals, cosine falloff.

    Returns
    -------
    displacement : (n, 3) float
    strength : (n,) float
    """
    rho = np.linalg.norm(points - centre, axis=1) / radius
    strength = np.where(rho < 1.0, np.cos(0.5 * np.pi * np.clip(rho, 0, 1)) ** 2, 0.0)
    return pull_mm * strength[:, None] * normals, strength


def parse_actuators(doc: dict, fdps: FeaturePointSet,
                     where: str = f"generic_face/{ACTUATORS_FILE}") -> tuple[Muscle, ...]:
    """Validate a parsed actuator document (``shift`` actuators)."""
    entries = doc.get("actuator", [])
    out: list[Muscle] = []
    for k, entry in enumerate(entries):
        label = f"{where}: actuator #{k + 1}"
        name = require(entry, "name", str, label)
        label = f"{where}: actuator {name}"
        if entry.get("type") != "shift":
            raise DataFileError(f"{label}: type must be 'shift'")
        region = entry.get("region", "skin")
        if region not in ACTUATOR_REGIONS:
            raise DataFileError(f"{label}: region must be one of {', '.join(ACTUATOR_REGIONS)}")
        direction = entry.get("direction")
        if not isinstance(direction, list) or len(direction) != 3 \
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in direction) \
                or not all(abs(x) <= 1e6 for x in direction) \
                or np.linalg.norm(direction) < 1e-9:
            raise DataFileError(f"{label}: direction must be three finite numbers, not all zero")
        mirror = bool(entry.get("mirror", False))
        for suffix, flip in ((("_left", False), ("_right", True)) if mirror else (("", False),)):
            d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
            if flip:
                d = d * [-1, 1, 1]
            out.append(Muscle(name=name + suffix, type="shift", region=region,
                              pull_mm=_number(entry, "pull_mm", label, lo=0, hi=50), stiffness=1.0,
                              centre=_anchor(entry.get("centre"), fdps, f"{label} centre", flip),
                              radius_x_mm=_number(entry, "radius_mm", label, lo=1, hi=200),
                              direction=tuple(map(float, d)), note=str(entry.get("note", ""))))
    return tuple(out)


@lru_cache(maxsize=2)
def load_actuators(path: str | None = None) -> tuple[Muscle, ...]:
    """The non-muscle actuators of ``generic_face/actuators.toml``."""
    source = Path(path) if path else generic_face_dir() / ACTUATORS_FILE
    return parse_actuators(load_versioned_toml(source, ACTUATORS_FORMAT), load_feature_points(),
                           file_label(source))


def shift_field(points: np.ndarray, centre: np.ndarray, radius: float, direction: np.ndarray,
                pull_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A region near ``centre`` moving along ``direction`` (cosine falloff to ``radius``)."""
    rho = np.linalg.norm(points - centre, axis=1) / radius
    strength = np.where(rho < 1.0, 0.5 * (1.0 + np.cos(np.pi * np.clip(rho, 0, 1))), 0.0)
    return pull_mm * strength[:, None] * np.asarray(direction)[None, :], strength
