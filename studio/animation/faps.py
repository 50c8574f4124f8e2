"""The MPEG-4 FAP layer: from FAP values to rig states.

Low-level FAPs (3-68) are in the face's own FAPUs, so one FAP stream animates
every face alike. Joint FAPs (jaw, eyelids, eyes, head, tongue roll) set the
rig's joints directly; "point" FAPs give feature-point displacements, and
the bounded actuator activations that best produce them are solved for (a
small bounded least-squares problem per frame). FAP 1 adds a blend of two
visemes (as low-level FAP values) and FAP 2 a blend of two expressions (as
action-unit mixes of muscle presets).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..base.errors import DataFileError, StudioError
from ..base.datafile import (DataFormat, check_keys, data_keys, entries, entry_where, file_label, load_versioned_toml,
                             require, table)
from ..base.paths import generic_face_dir
from .bounded import bounded_lstsq
from .rig import FaceRig, RigState, rotate_weighted

log = logging.getLogger(__name__)

#: Low-level FAP values beyond these are clamped (with a warning): four
#: times the face's reference distance for FAPU-valued FAPs, half a turn for
#: angles (AU = 1e-5 rad).
FAP_LIMIT_UNITS = 4096.0
FAP_LIMIT_AU = 314159.0

N_FAPS = 68
UNITS = ("MNS", "MW", "ENS", "ES", "IRISD", "AU")
DRIVES = ("point", "jaw_open", "jaw_thrust", "jaw_shift", "lid", "eye_yaw", "eye_pitch", "eye_thrust",
          "pupil", "tongue_roll", "head_pitch", "head_yaw", "head_roll")
DIRECTIONS = {"up": (1, 1.0), "down": (1, -1.0), "left": (0, 1.0), "right": (0, -1.0), "forward": (2, 1.0),
              "growing": (None, 1.0)}
VISEMES = 14
EXPRESSIONS = ("joy", "sadness", "anger", "fear", "disgust", "surprise")
#: Ridge weight on the solved activations (mm^2 per unit activation^2 of an
#: actuator of peak displacement RIDGE_REFERENCE_MM and stiffness 1; see FaceRig.activation_ridge).
POINT_RIDGE = 0.05
#: Weight of the rows of FAPs a frame leaves at zero, against 1 for the rows of
#: the FAPs it drives: those points should stay put, but not at the cost of
#: the driven points reaching their values (raising a lip corner must drag
#: the lip's midpoints a little).
IDLE_ROW_WEIGHT = 0.3

#: The kind of ``generic_face/faps.toml``.
FAPS_FORMAT = DataFormat("face-studio-faps", 1, "the MPEG-4 low-level FAPs", table(
    fap=entries("name", "number", "unit", "bidirectional", "direction", "group", "points", "drive")))
#: The kind of ``generic_face/visemes.toml``: a viseme's ``faps`` are keyed by
#: low-level FAP number.
VISEMES_FORMAT = DataFormat("face-studio-visemes", 1, "the MPEG-4 visemes", table(
    viseme=entries("number", "phonemes", faps=table(*map(str, range(3, N_FAPS + 1))))))
#: The kind of ``generic_face/expressions.toml``: an expression's ``units``
#: are keyed by action unit (checked against the action units where mixed).
EXPRESSIONS_FORMAT = DataFormat("face-studio-expressions", 1, "the MPEG-4 basic expressions", table(
    expression=entries("name", "number", units=data_keys())))


@dataclass(frozen=True)
class FAPDef:
    """One low-level FAP of ``generic_face/faps.toml``."""

    number: int
    name: str
    unit: str
    bidirectional: bool
    direction: str
    group: int
    points: tuple[str, ...]
    drive: str


@lru_cache(maxsize=1)
def load_faps() -> tuple[FAPDef, ...]:
    """FAPs 3-68, in number order."""
    source = generic_face_dir() / "faps.toml"
    doc = load_versioned_toml(source, FAPS_FORMAT)
    label = file_label(source)
    out = []
    for k, e in enumerate(doc.get("fap", [])):
        where = f"{label}: fap #{k + 1}"
        f = FAPDef(number=require(e, "number", int, where), name=require(e, "name", str, where),
                   unit=require(e, "unit", str, where), bidirectional=bool(e.get("bidirectional", True)),
                   direction=require(e, "direction", str, where), group=require(e, "group", int, where),
                   points=tuple(require(e, "points", list, where)), drive=require(e, "drive", str, where))
        if f.unit not in UNITS or f.drive not in DRIVES or f.direction not in DIRECTIONS:
            raise DataFileError(f"{where}: bad unit, drive or direction")
        out.append(f)
    if [f.number for f in out] != list(range(3, N_FAPS + 1)):
        raise DataFileError(f"{label}: FAPs 3..68 must all be listed, in order")
    return tuple(out)


@lru_cache(maxsize=1)
def _viseme_table() -> dict[int, tuple[tuple[str, ...], np.ndarray]]:
    source = generic_face_dir() / "visemes.toml"
    doc = load_versioned_toml(source, VISEMES_FORMAT)
    label = file_label(source)
    out = {}
    for k, e in enumerate(doc.get("viseme", [])):
        where = f"{label}: viseme #{k + 1}"
        number = require(e, "number", int, where)
        values = np.zeros(N_FAPS + 1)
        # the keys are FAP numbers 3..68 (VISEMES_FORMAT checked them)
        for key, v in require(e, "faps", dict, where).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise DataFileError(f"{where}: FAP {key}'s value must be a number")
            values[int(key)] = float(v)
        out[number] = (tuple(require(e, "phonemes", str, where).split()), values)
    if sorted(out) != list(range(1, VISEMES + 1)):
        raise DataFileError(f"{label}: visemes 1..14 must all be defined")
    return out


def load_visemes() -> dict[int, np.ndarray]:
    """Viseme number (1-14) -> low-level FAP values (index = FAP number, 0..68)."""
    return {n: values for n, (_, values) in _viseme_table().items()}


def viseme_phonemes() -> dict[int, tuple[str, ...]]:
    """Viseme number (1-14) -> its phonemes (MPEG-4's symbols)."""
    return {n: phonemes for n, (phonemes, _) in _viseme_table().items()}


def viseme_number(name) -> int:
    """1-14 for a viseme given by number or by one of its phonemes (MPEG-4's
    symbols, case-sensitive: "p", "A:", "tS", ...)."""
    table = _viseme_table()
    text = str(name).strip()
    if text.isdigit() and 1 <= int(text) <= VISEMES:
        return int(text)
    for number, (phonemes, _) in table.items():
        if text in phonemes:
            return number
    symbols = " ".join(p for n in sorted(table) for p in table[n][0])
    raise StudioError(f"unknown viseme {name!r}; give 1..{VISEMES} or a phoneme: {symbols}")


@lru_cache(maxsize=1)
def load_expression_units() -> dict[int, dict[str, float]]:
    """Expression number (1-6) -> action-unit weights."""
    source = generic_face_dir() / "expressions.toml"
    doc = load_versioned_toml(source, EXPRESSIONS_FORMAT)
    label = file_label(source)
    out = {}
    for k, e in enumerate(doc.get("expression", [])):
        where = f"{label}: expression #{k + 1}"
        out[require(e, "number", int, where)] = {str(a): float(w) for a, w in require(e, "units", dict, where).items()}
    if sorted(out) != list(range(1, 7)):
        raise DataFileError(f"{label}: expressions 1..6 must all be defined")
    return out


@lru_cache(maxsize=1)
def load_au_presets() -> dict[str, tuple[dict[str, float], dict[str, float]]]:
    """Action unit -> (muscle contractions by name, joint values) of au_presets.toml.

    A contraction of a muscle the rig does not have is refused (it would be
    dropped without a word when the presets are mixed).
    """
    from .fit import PRESETS_FORMAT
    from .muscles import load_actuators, load_muscles

    source = generic_face_dir() / "au_presets.toml"
    doc = load_versioned_toml(source, PRESETS_FORMAT)
    label = file_label(source)
    muscles = tuple(m.name for m in load_muscles() + load_actuators())
    out = {}
    for e in doc.get("unit", []):
        au = require(e, "au", str, label)
        contractions, joints = e.get("contractions", {}), e.get("joints", {})
        if not isinstance(contractions, dict) or not isinstance(joints, dict):
            raise DataFileError(f"{entry_where(label, 'unit', au)}: contractions and joints must be tables")
        check_keys(contractions, muscles, f"{entry_where(label, 'unit', au)}.contractions", "unknown muscle")
        out[au] = (dict(contractions), dict(joints))
    return out


def expression_number(name: str) -> int:
    """1-6 for an expression name (joy ... surprise)."""
    try:
        return EXPRESSIONS.index(str(name).lower()) + 1
    except ValueError:
        raise StudioError(f"unknown expression {name!r}; choose from {', '.join(EXPRESSIONS)}") from None


@dataclass
class FapFrame:
    """The FAPs of one frame.

    Attributes
    ----------
    values : (69,) float
        Low-level FAP values by number (indices 3..68 used), in FAPU.
    viseme : (int, int, int)
        viseme_select1, viseme_select2, viseme_blend (0..63: 63 is all select1).
    expression : (int, int, int, int)
        expression_select1, intensity1, expression_select2, intensity2 (0..63).
    """

    values: np.ndarray
    viseme: tuple[int, int, int] = (0, 0, 0)
    expression: tuple[int, int, int, int] = (0, 0, 0, 0)

    @classmethod
    def neutral(cls) -> "FapFrame":
        return cls(values=np.zeros(N_FAPS + 1))


def check_frame(frame: FapFrame, where: str = "FAP frame") -> tuple[FapFrame, list[str]]:
    """Validate a frame; clamp absurd low-level values (returned as warnings)."""
    s1, s2, blend = frame.viseme
    if not (0 <= s1 <= VISEMES and 0 <= s2 <= VISEMES):
        raise StudioError(f"{where}: viseme_select must be 0..{VISEMES}, not {s1}/{s2}")
    if not 0 <= blend <= 63:
        raise StudioError(f"{where}: viseme_blend must be 0..63, not {blend}")
    e1, i1, e2, i2 = frame.expression
    if not (0 <= e1 <= 6 and 0 <= e2 <= 6):
        raise StudioError(f"{where}: expression_select must be 0..6, not {e1}/{e2}")
    if not (0 <= i1 <= 63 and 0 <= i2 <= 63):
        raise StudioError(f"{where}: expression intensity must be 0..63, not {i1}/{i2}")
    values = np.asarray(frame.values, dtype=np.float64).copy()
    if values.shape != (N_FAPS + 1,):
        raise StudioError(f"{where}: FAP values must have {N_FAPS + 1} entries (index = FAP number)")
    if not np.isfinite(values).all():
        raise StudioError(f"{where}: FAP values contain NaN or infinity")
    warnings = []
    for f in load_faps():
        limit = FAP_LIMIT_AU if f.unit == "AU" else FAP_LIMIT_UNITS
        lo = -limit if f.bidirectional else 0.0
        v = values[f.number]
        if not lo <= v <= limit:
            clamped = float(np.clip(v, lo, limit))
            warnings.append(f"{where}: FAP {f.number} {f.name} = {v:g} clamped to {clamped:g}")
            values[f.number] = clamped
    return FapFrame(values, tuple(map(int, frame.viseme)), tuple(map(int, frame.expression))), warnings


def check_track(track, where: str = "FAP stream") -> None:
    """Validate every frame of a track up front (raises on the first bad one)."""
    for k in range(len(track)):
        check_frame(FapFrame(track.values[k], tuple(track.visemes[k]), tuple(track.expressions[k])),
                    f"{where}: frame {k}")


class FapAnimator:
    """Turns FAP frames into rig states for one face."""

    def __init__(self, rig: FaceRig):
        self.rig = rig
        self.faps = load_faps()
        fapu = rig.fapu.units
        self.unit_mm = {u: (fapu[u] if u != "AU" else fapu["AU"]) for u in UNITS}
        names = rig.muscle_names
        self.index = {n: k for k, n in enumerate(names)}
        self.lo, self.hi = rig.bounds
        # point FAP rows: (FAP, feature point, axis)
        rows, self.row_faps, self.row_sign = [], [], []
        fdps = rig.fdps
        at_points = _fdp_basis(rig)
        for f in self.faps:
            if f.drive != "point":
                continue
            axis, sign = DIRECTIONS[f.direction]
            for pid in f.points:
                rows.append(at_points[fdps.index(pid), axis])
                self.row_faps.append(f.number)
                self.row_sign.append(sign * self.unit_mm[f.unit])
        # joint-driven points (the chin, the lid margins) must not be moved by the
        # muscles on top of their joints: rows with a zero target
        self.row_points = [fdps.index(f.points[0]) for f in self.faps if f.drive == "point"
                           for _ in f.points]
        self.row_axes = [DIRECTIONS[f.direction][0] for f in self.faps if f.drive == "point" for _ in f.points]
        for pid, axis in (("2.1", 0), ("2.1", 1), ("2.1", 2), ("3.1", 1), ("3.2", 1), ("3.3", 1), ("3.4", 1)):
            rows.append(at_points[fdps.index(pid), axis])
            self.row_faps.append(0)
            self.row_sign.append(0.0)
        self.P = np.array(rows)  # (rows, actuators)
        self.row_faps = np.array(self.row_faps)
        self.row_sign = np.array(self.row_sign)
        self.n_point_rows = len(self.row_points)
        self._ridge = np.diag(rig.activation_ridge(POINT_RIDGE))
        self._jaw_table = self._jaw_lookup()
        self._lid_tables = self._lid_lookup()
        self._visemes = load_visemes()
        self._expr = {}
        self._warm = None  # the last bounded solve (a hint only: any start gives the same minimiser)

    def _jaw_lookup(self):
        """Chin (2.1) drop against jaw angle, for FAP 3."""
        rig = self.rig
        k = rig.fdps.index("2.1")
        row = rig.fdps.selector[k]
        verts, weights = row.indices, row.data
        angles = np.linspace(0.0, 0.9, 181)
        drops = []
        for a in angles:
            moved = rotate_weighted(rig.rest[verts], rig.jaw_pivot, rig.jaw_axis, rig.scan.jaw[verts] * a)
            drops.append(float(rig.rest[verts, 1] @ weights - moved[:, 1] @ weights))
        return angles, np.array(drops)

    def _jaw_rows_motion(self, angle: float) -> np.ndarray:
        """Jaw-only displacement of the point-FAP rows at a jaw angle (mm)."""
        rig = self.rig
        if getattr(self, "_row_selector", None) is None:
            # the rows' feature points as a selector over just the vertices they read
            sel = rig.fdps.selector[self.row_points]
            verts = np.unique(sel.indices)
            self._row_selector = (sel[:, verts].tocsr(), verts)
        sel, verts = self._row_selector
        rest = rig.rest[verts]
        moved = rotate_weighted(rest, rig.jaw_pivot, rig.jaw_axis, rig.scan.jaw[verts] * angle)
        d = np.asarray(sel @ (moved - rest))
        return d[np.arange(len(self.row_points)), self.row_axes]

    def _jaw_correction(self, value: float, angle: float) -> np.ndarray:
        """What the muscles add so the jaw moves the FAP points as on the generic face, in FAPU."""
        ref_values, ref_motion = reference_jaw_motion()
        if getattr(self, "_row_units", None) is None:
            self._row_units = np.array([self.unit_mm[f.unit] for f in self.faps if f.drive == "point"
                                        for _ in f.points])
        # linear interpolation of every row at once (np.interp's ends: held)
        k = int(np.clip(np.searchsorted(ref_values, value, side="right") - 1, 0, len(ref_values) - 2))
        t = float(np.clip((value - ref_values[k]) / (ref_values[k + 1] - ref_values[k]), 0.0, 1.0))
        expected = (1.0 - t) * ref_motion[k] + t * ref_motion[k + 1]
        return expected * self._row_units - self._jaw_rows_motion(angle)

    def _lid_lookup(self):
        """Vertical travel of each lid's margin point (3.1, 3.2 down; 3.3, 3.4 up) against closure."""
        rig = self.rig
        closures = np.linspace(-0.8, 1.6, 97)
        rows = [rig.fdps.index(i) for i in ("3.1", "3.2", "3.3", "3.4")]
        p0 = rig.fdps.positions(rig.rest)[rows, 1]
        travel = np.zeros((4, len(closures)))
        for k, c in enumerate(closures):
            st = rig.neutral()
            st.lid_close[:] = c
            p = rig.fdps.positions(rig.deform(st))[rows, 1]
            travel[:, k] = np.array([-1, -1, 1, 1]) * (p - p0)
        return [(closures, travel[j]) for j in range(4)]

    def lid_closures(self, values_irisd: np.ndarray) -> np.ndarray:
        """Lid closures for FAPs 19-22 (IRISD): a top and bottom pair summing to
        1024 closes the eye with the margins meeting; more is clamped there."""
        v = np.array(values_irisd, dtype=np.float64)
        for up, low in ((0, 2), (1, 3)):
            total = v[up] + v[low]
            if total > 1024.0:
                v[up], v[low] = v[up] * 1024.0 / total, v[low] * 1024.0 / total
        out = np.zeros(4)
        gap = [self.rig.fapu.IRISD0] * 4
        for j in range(4):
            closures, travel = self._lid_tables[j]
            # travel is increasing in closure: invert it
            out[j] = np.interp(v[j] * gap[j] / 1024.0, travel, closures)
        return out

    def expression_preset(self, number: int) -> tuple[np.ndarray, dict]:
        """Activations and joints of an expression at full intensity."""
        if number not in self._expr:
            presets = load_au_presets()
            c = np.zeros(len(self.rig.muscles))
            joints: dict[str, float] = {}
            for au, w in load_expression_units()[number].items():
                if au not in presets:
                    raise DataFileError(f"expressions.toml: {au} has no fitted preset in au_presets.toml")
                contr, jv = presets[au]
                for name, value in contr.items():
                    if name in self.index:
                        c[self.index[name]] += w * value
                for name, value in jv.items():
                    joints[name] = joints.get(name, 0.0) + w * value
            self._expr[number] = (np.clip(c, self.lo, self.hi), joints)
        return self._expr[number]

    def state(self, frame: FapFrame, mix: np.ndarray | None = None) -> RigState:
        """The rig state of a (validated) FAP frame.

        ``mix`` : (6,) float, optional
            Fractions of the six expressions' full intensity to use instead of
            the frame's FAP 2 (which blends at most two).
        """
        v = np.array(frame.values, dtype=np.float64)
        s1, s2, blend = frame.viseme
        if s1 or s2:
            t = blend / 63.0
            v = v + (t * self._visemes[s1] if s1 else 0) + ((1 - t) * self._visemes[s2] if s2 else 0)
        st = self.rig.neutral()
        c0 = np.zeros(len(self.rig.muscles))
        joints = {}
        e1, i1, e2, i2 = frame.expression
        if mix is None:
            pairs = [(e, i / 63.0) for e, i in ((e1, i1), (e2, i2)) if e and i]
        else:
            pairs = [(k + 1, float(t)) for k, t in enumerate(mix) if t]
        for e, t in pairs:
            c, jv = self.expression_preset(e)
            c0 += t * c
            for name, value in jv.items():
                joints[name] = joints.get(name, 0.0) + t * value
        c0 = np.clip(c0, self.lo, self.hi)
        u = self.unit_mm
        # joints: the FAPs' own, on top of the expression's
        drop = v[3] * u["MNS"]
        st.jaw_open = joints.get("jaw_open", 0.0) + float(np.interp(drop, self._jaw_table[1], self._jaw_table[0]))
        w_chin = max(self.rig.scan.jaw[self.rig.fdps.selector[self.rig.fdps.index("2.1")].indices[0]], 1e-3)
        st.jaw_thrust = joints.get("jaw_thrust", 0.0) + v[14] * u["MNS"] / (w_chin * self.rig.scale)
        st.jaw_shift = joints.get("jaw_shift", 0.0) - v[15] * u["MW"] / (w_chin * self.rig.scale)
        lids = self.lid_closures(np.array([v[19], v[20], v[21], v[22]]))
        st.lid_close = lids + np.array([joints.get("upper_lids", 0.0)] * 2 + [joints.get("lower_lids", 0.0)] * 2)
        st.eye_yaw = np.array([v[23], v[24]]) * u["AU"] + joints.get("gaze_yaw", 0.0)
        st.eye_pitch = np.array([v[25], v[26]]) * u["AU"] + joints.get("gaze_pitch", 0.0)
        st.eye_thrust = np.array([v[27], v[28]]) * u["ES"]
        st.pupil = np.array([v[29], v[30]]) * u["IRISD"]
        st.head = np.array([v[48], v[49], v[50]]) * u["AU"]
        # point FAPs: bounded activations on top of the expression's. The jaw's
        # effect on the FAPs' points is brought to what it is on the generic
        # face in FAPU, so every face moves alike.
        target = v[self.row_faps] * self.row_sign
        if v[3]:
            target[: self.n_point_rows] += self._jaw_correction(v[3], st.jaw_open)
        c = c0.copy()
        roll = v[47] * u["AU"]
        for side in ("left", "right"):
            k = self.index.get(f"tongue_border_up_{side}")
            if k is not None:
                c[k] = np.clip(c[k] + roll / 0.3, self.lo[k], self.hi[k])  # 0.3 rad rolls the borders fully
        if np.any(target):
            w = np.where((v[self.row_faps] != 0) | (self.row_faps == 0), 1.0, IDLE_ROW_WEIGHT)
            a = np.vstack([w[:, None] * self.P, self._ridge])
            b = np.concatenate([w * target, np.zeros(len(c))])
            # neighbouring frames rest on nearly the same bounds: start from the last's
            sol = bounded_lstsq(a, b, self.lo - c, self.hi - c, self._warm)
            self._warm = sol
            c = c + sol.x
        st.contractions = np.clip(c, self.lo, self.hi)
        return st


@lru_cache(maxsize=1)
def reference_jaw_motion() -> tuple[np.ndarray, np.ndarray]:
    """On the generic face: FAP 3 values and the jaw-only motion of each point-FAP
    row, in that row's FAPU (so other faces can move alike)."""
    from ..generic.mesh import load_generic_mesh

    ref = FapAnimator.__new__(FapAnimator)  # only the jaw geometry is needed
    rig = FaceRig(load_generic_mesh().vertices, build=False)
    ref.rig, ref.faps = rig, load_faps()
    ref.unit_mm = {u: rig.fapu.units[u] for u in UNITS}
    ref.row_points = [rig.fdps.index(f.points[0]) for f in ref.faps if f.drive == "point" for _ in f.points]
    ref.row_axes = [DIRECTIONS[f.direction][0] for f in ref.faps if f.drive == "point" for _ in f.points]
    ref._jaw_table = FapAnimator._jaw_lookup(ref)
    units = np.array([ref.unit_mm[f.unit] for f in ref.faps if f.drive == "point" for _ in f.points])
    values = np.linspace(0, 2000, 81)
    motion = np.array([FapAnimator._jaw_rows_motion(ref, float(np.interp(v * ref.unit_mm["MNS"], ref._jaw_table[1],
                                                                          ref._jaw_table[0]))) / units
                       for v in values])
    return values, motion


def _fdp_basis(rig: FaceRig) -> np.ndarray:
    """(84, 3, actuators) feature-point displacement per unit activation."""
    sel = rig.fdps.selector
    basis = rig.basis.astype(np.float64)  # (A, V, 3)
    return np.stack([np.asarray(sel @ basis[:, :, c].T) for c in range(3)], axis=1)
