"""Tune the muscle parameters of generic_face/muscles.toml against the ICT scans.

    .venv/bin/python scripts/tune_muscles.py [--sweeps 1] [--evals 200] [--only NAME ...]

A developer tool, run when the muscle design changes. For each muscle in
turn (a mirrored pair moves together) it searches its attachment offsets,
zone, falloff, slide and pull within plausible bounds (Powell's method) to
minimise the sum over all action units of the squared relative residual of
the fit (see studio/animation/fit.py); joints stay at their first fitted
values and the skin's spring system is kept fixed while searching. The file
is then rewritten with the tuned values (its header and notes kept); run
`face-studio fit-muscles` afterwards to refit the presets.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear, minimize

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from studio.animation.fit import CONTRACTION_RIDGE, UnitFitter, joint_state, load_action_units, scan_displacement  # noqa: E402
from studio.animation.muscles import FORMAT as MUSCLES_FORMAT, parse_muscles  # noqa: E402
from studio.animation.rig import FaceRig, ridge_roots  # noqa: E402
from studio.generic.feature_points import load_feature_points  # noqa: E402
from studio.generic.mesh import load_generic_mesh  # noqa: E402

#: Contraction 1 is this much beyond the strongest scanned action unit: the
#: strongest ICT action-unit preset uses 1 / 1.4 of each muscle's range.
MUSCLE_HEADROOM = 1.4

MUSCLES = ROOT / "generic_face" / "muscles.toml"

LINEAR = [("tail", 0), ("tail", 1), ("tail", 2), ("head", 0), ("head", 1), ("head", 2),
          "zone_deg", "falloff_start", "falloff_end", "rise_from", "slide", "pull_mm"]
SPHINCTER = [("centre", 0), ("centre", 1), ("centre", 2), "radius_x_mm", "radius_y_mm", "protrude_mm", "pull_mm"]
INFLATION = [("centre", 0), ("centre", 1), ("centre", 2), "radius_x_mm", "pull_mm"]
BOUNDS = {"zone_deg": (8, 70), "falloff_start": (0.4, 1.3), "falloff_end": (1.05, 2.5), "rise_from": (0.0, 0.9),
          "slide": (0.0, 1.0), "pull_mm": (0.5, 45.0), "radius_x_mm": (5, 60), "radius_y_mm": (5, 60),
          "protrude_mm": (-15, 15)}
OFFSET_RANGE = 20.0


def keys_of(entry):
    return {"linear": LINEAR, "sphincter": SPHINCTER, "inflation": INFLATION}[entry["type"]]


def get(entry, key):
    if isinstance(key, tuple):
        return float(entry[key[0]].get("offset_mm", [0, 0, 0])[key[1]])
    return float(entry.get(key, {"rise_from": 0.0, "slide": 1.0, "protrude_mm": 0.0}.get(key, 0.0)))


def put(entry, key, value):
    if isinstance(key, tuple):
        off = list(entry[key[0]].get("offset_mm", [0.0, 0.0, 0.0]))
        off[key[1]] = round(float(value), 2)
        entry[key[0]]["offset_mm"] = off
    else:
        entry[key] = round(float(value), 3)


class Tuner:
    def __init__(self, doc):
        self.doc = doc
        self.mesh, self.fdps = load_generic_mesh(), load_feature_points()
        self.rig = FaceRig(self.mesh.vertices, muscles=parse_muscles(doc, self.fdps))
        fitter = UnitFitter(self.rig)
        self.face = fitter.face
        self.units = load_action_units()
        self.targets = []
        for unit in self.units:
            scan = scan_displacement(unit)
            _, joints, _ = fitter.fit(scan, unit.joints)
            jp = self.rig.deform(joint_state(self.rig, joints))[self.face] - self.rig.rest[self.face]
            self.targets.append((scan[self.face] - jp).reshape(-1))
        self.norms = np.array([np.linalg.norm(scan_displacement(u)[self.face]) for u in self.units])
        self.A = self.rig.basis[:, self.face, :].astype(np.float64).reshape(len(self.rig.muscles), -1).T
        self.index = {m.name: k for k, m in enumerate(self.rig.muscles)}
        self.stiffness = np.array([m.stiffness for m in self.rig.muscles])

    def residuals(self, A=None) -> np.ndarray:
        A = self.A if A is None else A
        # the fitter's ridge, from each column's peak displacement (face region;
        # columns that do not reach the face, the shift actuators, get a token weight)
        peak = np.linalg.norm(A.reshape(len(self.face), 3, -1), axis=1).max(axis=0) / self.rig.scale
        ridge = ridge_roots(np.maximum(peak, 1e-3), self.stiffness, CONTRACTION_RIDGE) ** 2
        G = A.T @ A + np.diag(ridge)
        L = np.linalg.cholesky(G)
        out = []
        for t, norm in zip(self.targets, self.norms):
            h = A.T @ t
            b = np.linalg.solve(L, h)
            c = lsq_linear(L.T, b, bounds=(0, 1), method="bvls").x
            r2 = max(t @ t - 2 * c @ h + c @ (A.T @ (A @ c)), 0.0)
            out.append(np.sqrt(r2) / norm)
        return np.array(out)

    def columns(self, entry):
        muscles = parse_muscles({"format_version": 1, "muscle": [entry]}, self.fdps)
        cols = {}
        for m in muscles:
            field, _ = self.rig.muscle_field(m)
            relaxed = self.rig.sheet.relax(field)
            cols[self.index[m.name]] = relaxed[self.face].reshape(-1)
        return cols

    def tune(self, k: int, evals: int) -> float:
        entry = self.doc["muscle"][k]
        keys = keys_of(entry)
        x0 = np.array([get(entry, key) for key in keys])
        bounds = []
        for key, x in zip(keys, x0):
            if isinstance(key, tuple):
                bounds.append((x - OFFSET_RANGE, x + OFFSET_RANGE))
            else:
                lo, hi = BOUNDS[key]
                bounds.append((lo, hi))
        x0 = np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])
        base = float((self.residuals() ** 2).sum())

        def objective(x):
            trial = copy.deepcopy(entry)
            for key, v in zip(keys, x):
                put(trial, key, v)
            if trial.get("falloff_end", 2) <= trial.get("falloff_start", 1) + 0.02:
                return base + 10.0
            A = self.A.copy()
            for col, values in self.columns(trial).items():
                A[:, col] = values
            return float((self.residuals(A) ** 2).sum())

        res = minimize(objective, x0, method="Powell", bounds=bounds,
                       options={"maxfev": evals, "xtol": 1e-2, "ftol": 1e-4})
        if res.fun < base:
            for key, v in zip(keys, res.x):
                put(entry, key, v)
            for col, values in self.columns(entry).items():
                self.A[:, col] = values
        return min(res.fun, base)


def write(doc, header: str) -> str:
    out = [header.rstrip(), "", MUSCLES_FORMAT.header()]
    order = ["name", "type", "mirror", "half", "tail", "head", "centre", "zone_deg", "falloff_start", "falloff_end",
             "rise_from", "slide", "radius_x_mm", "radius_y_mm", "protrude_mm", "pull_mm", "region", "stiffness", "note"]
    for entry in doc["muscle"]:
        out.append("[[muscle]]")
        for key in order + [k for k in entry if k not in order]:
            if key not in entry:
                continue
            v = entry[key]
            if isinstance(v, dict):
                parts = [f'points = [{", ".join(repr(p).replace(chr(39), chr(34)) for p in v["points"])}]']
                if "weights" in v:
                    parts.append(f'weights = [{", ".join(str(w) for w in v["weights"])}]')
                parts.append(f'offset_mm = [{", ".join(f"{float(o):.2f}" for o in v.get("offset_mm", [0, 0, 0]))}]')
                out.append(f"{key} = {{ {', '.join(parts)} }}")
            elif isinstance(v, bool):
                out.append(f"{key} = {'true' if v else 'false'}")
            elif isinstance(v, str):
                out.append(f'{key} = "{v}"')
            else:
                out.append(f"{key} = {v}")
        out.append("")
    return "\n".join(out)


def normalise(doc) -> None:
    """Rescale each muscle's pull so that its strongest use in au_presets.toml is
    1 / MUSCLE_HEADROOM of its range (the fits do not change: the ridge is
    charged per millimetre, not per unit contraction). Refit the presets after."""
    from studio.animation.faps import load_au_presets

    use: dict[str, float] = {}
    for contractions, _ in load_au_presets().values():
        for name, value in contractions.items():
            base = name.removesuffix("_left").removesuffix("_right")
            use[base] = max(use.get(base, 0.0), float(value))
    for entry in doc["muscle"]:
        peak = use.get(entry["name"], 0.0)
        if peak <= 0:
            print(f"{entry['name']:<32} unused by the presets: left as is")
            continue
        factor = peak * MUSCLE_HEADROOM
        for key in ("pull_mm", "protrude_mm"):
            if key in entry:
                entry[key] = round(float(entry[key]) * factor, 3)
        print(f"{entry['name']:<32} strongest use {peak:.3f} -> pull x {factor:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweeps", type=int, default=1)
    ap.add_argument("--evals", type=int, default=200)
    ap.add_argument("--only", nargs="*", default=None, help="muscle names (as in the file, without _left/_right)")
    ap.add_argument("--normalise", action="store_true",
                    help="only rescale the pulls to the presets' strongest use (then run fit-muscles --write)")
    args = ap.parse_args()
    text = MUSCLES.read_text()
    header = text[: text.index("\nformat = ")]  # the comments above the kind and version
    doc = tomllib.loads(text)
    if args.normalise:
        normalise(doc)
        MUSCLES.write_text(write(doc, header))
        return
    tuner = Tuner(doc)
    start = tuner.residuals()
    print(f"start: median residual {np.median(start):.3f}, sum of squares {float((start ** 2).sum()):.3f}", flush=True)
    for sweep in range(args.sweeps):
        for k, entry in enumerate(doc["muscle"]):
            if args.only and entry["name"] not in args.only:
                continue
            t = time.time()
            score = tuner.tune(k, args.evals)
            now = tuner.residuals()
            print(f"sweep {sweep + 1} {entry['name']:<32} sum sq {score:.3f}  median {np.median(now):.3f} "
                  f"({time.time() - t:.0f} s)", flush=True)
            MUSCLES.write_text(write(doc, header))
    end = tuner.residuals()
    for unit, r0, r1 in zip(tuner.units, start, end):
        print(f"{unit.au:<6} {r0:.3f} -> {r1:.3f}")
    print(f"median residual {np.median(start):.3f} -> {np.median(end):.3f}")


if __name__ == "__main__":
    main()
