"""Caricatures keep the identity: figures for the caricature generator.

    .venv/bin/python benchmarks/bench_caricature.py [--faces 100]

On the first ``--faces`` database faces (with the target and the ratio
measured / target):

- identity kept: the caricature at factor 1.5 is nearest, in proportion space
  (population SD units), to its own source among all database faces;
- its Mahalanobis distance from the mean face (the PCA model, after a rigid
  alignment) over the source's;
- distinctiveness (length of the proportions vector) rising with the factor
  (0.5, 1, 1.5, 2) on every face;
- flipped triangles after calibration at factor 2 (none allowed), and how
  far the feature points gave way where the mesh blended back to the source
  (or was pushed out of the eyeballs and teeth) to avoid folds and
  penetration (the largest per face);
- skin left inside the rigid parts at factor 2 (none allowed: see
  ``studio/calibration/clearance.py``), and the calibration time;

for the difference caricature (the default) and for the top-5 proportions one.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from report import print_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=100)
    args = ap.parse_args()
    from studio.studio import Studio

    studio = Studio()
    db, model, stats = studio.database, studio.model, studio.proportion_stats
    print(f"Face Studio caricature benchmark - {platform.node()}, Python {platform.python_version()}")
    rows = []
    for label, kw in (("difference", {}), ("top-5 proportions", {"top": 5})):
        nearest_self, growth, monotonic, folded, folds, times, give = 0, [], 0, 0, 0, [], []
        pierced, deepest, cal_times = 0, [], []
        for i in range(args.faces):
            x = db.fdps[i]
            source = studio.face_from_fdps(x, name=f"db{i}")
            t = time.perf_counter()
            _, c15 = studio.caricature(source, 1.5, **kw)
            times.append(time.perf_counter() - t)
            d = np.linalg.norm((stats.population - stats.proportions.evaluate(c15.points)) / stats.sd, axis=1)
            nearest_self += int(np.argmin(d) == i)
            growth.append(float(model.mahalanobis(c15.points, align=True) / model.mahalanobis(x, align=True)))
            dist = [studio.caricature(source, f, **kw)[1].distinctiveness for f in (0.5, 1.0, 1.5, 2.0)]
            monotonic += int(np.all(np.diff(dist) > 0))
            face, _ = studio.caricature(source, 2.0, **kw)
            _ = source.calibration  # the fold reference, calibrated first (not timed)
            t = time.perf_counter()
            cal = face.calibration
            cal_times.append(time.perf_counter() - t)
            deepest.append(cal.penetration_mm)
            pierced += int(cal.penetration_mm > 0)
            n = cal.folds_left
            give.append(float(face.calibration.fdp_error_mm.max()))
            folded += int(n > 0)
            folds += n
            face.release()
        n = args.faces
        g = float(np.median(growth))
        rows += [(f"{label}: x1.5 nearest to its own source", f"{nearest_self} / {n}", ">= 95 %",
                  f"{nearest_self / n / 0.95:.2f}"),
                 (f"{label}: x1.5 Mahalanobis growth (median; min)", f"{g:.2f}; {min(growth):.2f}", ">= 1.4",
                  f"{min(growth) / 1.4:.2f}"),
                 (f"{label}: distinctiveness rising 0.5-1-1.5-2", f"{monotonic} / {n}", f"{n} / {n}",
                  f"{monotonic / n:.2f}"),
                 (f"{label}: x2 faces with flipped triangles", f"{folded} / {n}", f"0 / {n}", "-"),
                 (f"{label}: x2 flipped triangles in all", f"{folds}", "0", "-"),
                 (f"{label}: x2 feature points giving way (max mm; median, p90)",
                  f"{np.median(give):.1f}; {np.percentile(give, 90):.1f}", "-", "-"),
                 (f"{label}: x2 faces with skin inside a rigid part", f"{pierced} / {n}", f"0 / {n}", "-"),
                 (f"{label}: x2 deepest skin inside a rigid part (max)", f"{max(deepest):.2f} mm", "0", "-"),
                 (f"{label}: time per caricature (median)", f"{np.median(times) * 1e3:.1f} ms", "-", "-"),
                 (f"{label}: x2 calibration time (median; max)",
                  f"{np.median(cal_times) * 1e3:.0f}; {max(cal_times) * 1e3:.0f} ms", "-", "-")]
    print_table(rows)


if __name__ == "__main__":
    main()
