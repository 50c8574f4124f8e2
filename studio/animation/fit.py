"""Fitting the muscles to the light-stage scans of FACS action units.

For each action unit of ``generic_face/action_units.toml`` the measured
displacement (the sum of its ICT expression shapes) is matched by the rig:
bounded muscle contractions (0..1) found by bounded linear least squares,
nested inside a bounded search over the unit's joints (jaw, lids, gaze). The
quality is the relative residual ``|d_muscle - d_scan| / |d_scan|`` over the
face region.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear, minimize

from ..base.errors import DataFileError
from ..generic.mesh import load_generic_mesh
from ..base.datafile import DataFormat, data_keys, entries, file_label, load_versioned_toml, require, table
from ..base.paths import generic_face_dir
from .rig import FaceRig, RigState

UNITS_FILE = "action_units.toml"

#: Joints a unit may use, with their bounds.
JOINTS = {
    "jaw_open": (0.0, 0.6),
    "jaw_thrust": (-3.0, 8.0),
    "jaw_shift": (-10.0, 10.0),
    "upper_lids": (-0.8, 1.3),
    "lower_lids": (-0.5, 1.5),
    "gaze_yaw": (-0.8, 0.8),
    "gaze_pitch": (-0.8, 0.8),
}
#: The kind of ``generic_face/action_units.toml``.
UNITS_FORMAT = DataFormat("face-studio-action-units", 1, "the action units the ICT scans measure", table(
    unit=entries("au", "name", "scans", "joints")))
#: The kind of ``generic_face/au_presets.toml`` (written by :func:`presets_document`):
#: the keys of ``contractions`` are muscle names, checked where the presets are read.
PRESETS_FORMAT = DataFormat("face-studio-au-presets", 1, "the fitted action-unit presets", table(
    unit=entries("au", "name", "residual", "scan_peak_mm", contractions=data_keys(), joints=table(*JOINTS))))
#: Ridge weight that keeps contractions unnecessary to the fit at zero (mm^2
#: per unit contraction^2 of a muscle of peak displacement RIDGE_REFERENCE_MM
#: and stiffness 1; see FaceRig.activation_ridge).
CONTRACTION_RIDGE = 1.0


@dataclass(frozen=True)
class ActionUnit:
    au: str
    name: str
    scans: tuple[str, ...]
    joints: tuple[str, ...] = ()


@dataclass
class UnitFit:
    """The rig's best reproduction of one action unit."""

    unit: ActionUnit
    contractions: np.ndarray  #: (M,) 0..1
    joints: dict = field(default_factory=dict)
    residual: float = 1.0  #: |d_model - d_scan| / |d_scan| over the face region
    scan_peak_mm: float = 0.0


@lru_cache(maxsize=2)
def load_action_units(path: str | None = None) -> tuple[ActionUnit, ...]:
    """The action units the ICT scans measure."""
    source = Path(path) if path else generic_face_dir() / UNITS_FILE
    doc = load_versioned_toml(source, UNITS_FORMAT)
    label = file_label(source)
    names = set(load_generic_mesh().expression_names)
    out = []
    for k, entry in enumerate(doc.get("unit", [])):
        where = f"{label}: unit #{k + 1}"
        au = require(entry, "au", str, where)
        scans = tuple(require(entry, "scans", list, where))
        bad = [str(s) for s in scans if not isinstance(s, str) or s not in names]
        if bad or not scans:
            raise DataFileError(f"{where}: unknown ICT expression(s) {', '.join(bad) or '(none)'}")
        joints = entry.get("joints", [])
        if not isinstance(joints, list) or any(not isinstance(j, str) or j not in JOINTS for j in joints):
            raise DataFileError(f"{where}: joints must be among {', '.join(JOINTS)}")
        out.append(ActionUnit(au=au, name=str(entry.get("name", au)), scans=scans, joints=tuple(joints)))
    if not out:
        raise DataFileError(f"{label}: no [[unit]] tables")
    return tuple(out)


def scan_displacement(unit: ActionUnit) -> np.ndarray:
    """(V, 3) measured displacement of a unit (mm)."""
    mesh = load_generic_mesh()
    names = list(mesh.expression_names)
    return sum(mesh.expression_deltas[names.index(s)].astype(np.float64) for s in unit.scans)


def joint_state(rig: FaceRig, values: dict) -> RigState:
    """A rig state with only the given joints set."""
    st = rig.neutral()
    st.jaw_open = values.get("jaw_open", 0.0)
    st.jaw_thrust = values.get("jaw_thrust", 0.0)
    st.jaw_shift = values.get("jaw_shift", 0.0)
    st.lid_close = np.array([values.get("upper_lids", 0.0)] * 2 + [values.get("lower_lids", 0.0)] * 2)
    st.eye_yaw = np.full(2, values.get("gaze_yaw", 0.0))
    st.eye_pitch = np.full(2, values.get("gaze_pitch", 0.0))
    return st


class UnitFitter:
    """Bounded fits of the rig to measured displacement fields (face region)."""

    def __init__(self, rig: FaceRig):
        self.rig = rig
        self.face = np.arange(*rig.mesh.groups["face"])
        # the fit uses the muscles only (not the tongue/nose/ear shift actuators)
        self.cols = np.array([k for k, m in enumerate(rig.muscles) if m.type != "shift"])
        basis = rig.basis[self.cols][:, self.face, :].astype(np.float64).reshape(len(self.cols), -1).T
        ridge = rig.activation_ridge(CONTRACTION_RIDGE)[self.cols]
        self.A = np.vstack([basis, np.diag(ridge)])

    def _muscles(self, target: np.ndarray) -> tuple[np.ndarray, float]:
        b = np.concatenate([target.reshape(-1), np.zeros(self.A.shape[1])])
        sol = lsq_linear(self.A, b, bounds=(0.0, 1.0), method="bvls")
        fitted = self.A[: -self.A.shape[1]] @ sol.x
        full = np.zeros(len(self.rig.muscles))
        full[self.cols] = sol.x
        return full, float(np.linalg.norm(fitted - target.reshape(-1)))

    def fit(self, target: np.ndarray, joints: tuple[str, ...] = ()) -> tuple[np.ndarray, dict, float]:
        """Fit a (V, 3) displacement field: contractions, joint values, relative residual."""
        rest = self.rig.rest[self.face]
        goal = np.asarray(target, dtype=np.float64)[self.face]
        norm = float(np.linalg.norm(goal))

        def joint_part(x):
            st = joint_state(self.rig, dict(zip(joints, x)))
            return self.rig.deform(st)[self.face] - rest

        def cost(x):
            return self._muscles(goal - joint_part(x))[1]

        values = {}
        if joints:
            bounds = [JOINTS[j] for j in joints]
            best = None
            # a coarse start on the joints alone, then a bounded local search
            grids = [np.linspace(lo, hi, 7) for lo, hi in bounds]
            starts = np.array(np.meshgrid(*grids)).reshape(len(joints), -1).T
            scores = [np.linalg.norm(goal - joint_part(x)) for x in starts]
            x0 = starts[int(np.argmin(scores))]
            best = minimize(cost, x0, method="Powell", bounds=bounds, options={"xtol": 1e-3, "ftol": 1e-4})
            values = dict(zip(joints, map(float, best.x)))
        c, res = self._muscles(goal - joint_part([values[j] for j in joints]) if joints else goal)
        return c, values, res / max(norm, 1e-12)


def fit_action_units(rig: FaceRig | None = None, progress=None) -> list[UnitFit]:
    """Fit every action unit on the generic face (several minutes).

    ``progress(done, total, au)``, if given, is called as the fit starts
    (``done`` 0, ``au`` "") and after each unit."""
    units = load_action_units()
    if progress is not None:
        progress(0, len(units), "")
    rig = rig or FaceRig(load_generic_mesh().vertices)
    fitter = UnitFitter(rig)
    fits = []
    for unit in units:
        scan = scan_displacement(unit)
        c, joints, res = fitter.fit(scan, unit.joints)
        fits.append(UnitFit(unit=unit, contractions=c, joints=joints, residual=res,
                            scan_peak_mm=float(np.linalg.norm(scan[fitter.face], axis=1).max())))
        if progress is not None:
            progress(len(fits), len(units), unit.au)
    return fits


def presets_document(fits: list[UnitFit], muscle_names: tuple[str, ...]) -> str:
    """TOML text of the fitted presets (written by the fit command)."""
    lines = [
        "# Action-unit presets fitted to the ICT light-stage scans.",
        "#",
        "# GENERATED by `face-studio fit-muscles` (studio/animation/fit.py) from",
        "# generic_face/muscles.toml and generic_face/action_units.toml; do not edit by",
        "# hand. Each unit: the muscle contractions (0..1, names of muscles.toml with",
        "# _left/_right for mirrored muscles) and joint values (jaw_open in rad,",
        "# jaw_thrust/jaw_shift in mm, lid closures, gaze in rad) that best reproduce",
        "# the scan, and the relative residual |d_muscle - d_scan| / |d_scan| over the",
        "# face region (ICT vertices 0-9408).",
        "",
        PRESETS_FORMAT.header(),
    ]
    for f in fits:
        lines += ["[[unit]]", f'au = "{f.unit.au}"', f'name = "{f.unit.name}"',
                  f"residual = {f.residual:.4f}", f"scan_peak_mm = {f.scan_peak_mm:.3f}"]
        used = {n: round(float(c), 4) for n, c in zip(muscle_names, f.contractions) if c > 1e-4}
        lines.append("contractions = { " + ", ".join(f"{n} = {v}" for n, v in used.items()) + " }")
        lines.append("joints = { " + ", ".join(f"{n} = {round(v, 5)}" for n, v in f.joints.items()) + " }")
        lines.append("")
    return "\n".join(lines)


def fit_table(fits: list[UnitFit]) -> str:
    """A printable table of the fits."""
    rows = [f"{'unit':<6} {'name':<28} {'scans':<34} {'peak mm':>8} {'residual':>9}"]
    for f in fits:
        rows.append(f"{f.unit.au:<6} {f.unit.name:<28} {'+'.join(f.unit.scans)[:34]:<34} "
                    f"{f.scan_peak_mm:8.2f} {f.residual:9.3f}")
    res = np.array([f.residual for f in fits])
    rows.append(f"median relative residual {np.median(res):.3f} over {len(fits)} units; mean {res.mean():.3f}")
    return "\n".join(rows)
