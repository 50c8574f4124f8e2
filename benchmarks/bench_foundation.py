"""Speed of the foundation: random FDP sets, calibration, rendering, export.

Run from the checkout (after the Quickstart's setup):

    .venv/bin/python benchmarks/bench_foundation.py [--faces 200] [--frames 30]

Prints each figure with its target and the ratio measured / target (> 1 is
better than the target for rates, < 1 for times). Figures, not pass/fail: the
machine is shared and timings are noisy, so compare within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from report import print_table


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=200, help="faces to calibrate (default 200)")
    ap.add_argument("--frames", type=int, default=30, help="frames to render (default 30)")
    args = ap.parse_args()

    from studio.studio import Studio

    t0 = time.perf_counter()
    s = Studio()
    s.model, s.calibrator.operator(), s.calibrator.fitter, s.calibrator.untangler
    setup = time.perf_counter() - t0
    rows = []

    # random FDP sets (PCA sample + rigid-part fix), no calibration
    n_sets = 2000
    t = time.perf_counter()
    faces = s.random_faces(n_sets, seed=1, sigma=3.0)
    rate_sets = n_sets / (time.perf_counter() - t)
    rows.append(("random FDP sets per second", f"{rate_sets:,.0f} /s", "-", "-"))

    # calibration: FDP set -> dense calibrated head, no I/O, no rendering
    sets = np.stack([f.fdps for f in faces[: args.faces]])
    s.calibrator.calibrate(sets[0])
    times = [timed(lambda x=x: s.calibrator.calibrate(x), 1)[0] for x in sets]
    per_face = statistics.median(times)
    total_rate = len(sets) / sum(times)
    rows.append(("calibration time per face (median)", f"{per_face * 1e3:.2f} ms", "<= 10 ms",
                 f"{per_face * 1e3 / 10:.2f}"))
    rows.append(("calibrated dense faces per second", f"{total_rate:.0f} /s", ">= 100 /s", f"{total_rate / 100:.2f}"))

    # rendering a 512 x 512 frame (front view, renderer warm)
    verts = s.calibrator.calibrate(sets[1]).vertices
    s.renderer.render(verts, "front", 512)
    frames = timed(lambda: s.renderer.render(verts, "front", 512), args.frames)
    rows.append(("render time per 512x512 frame (median)", f"{statistics.median(frames) * 1e3:.0f} ms", "-", "-"))

    # export of one face in each format
    from studio.formats.glb import write_glb
    from studio.formats.mesh_export import write_obj, write_ply

    with tempfile.TemporaryDirectory() as tmp:
        for name, fn in (("OBJ+MTL", lambda: write_obj(Path(tmp) / "f.obj", verts)),
                         ("GLB", lambda: write_glb(Path(tmp) / "f.glb", verts)),
                         ("PLY", lambda: write_ply(Path(tmp) / "f.ply", verts))):
            fn()
            rows.append((f"export {name} per face (median)", f"{statistics.median(timed(fn, 5)) * 1e3:.0f} ms", "-", "-"))

    print(f"Face Studio foundation benchmark - {platform.node()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, renderer {os.environ.get('PYOPENGL_PLATFORM')}")
    print(f"one-time setup (data, database of {len(s.database)}, PCA, solves): {setup:.1f} s; "
          f"{len(sets)} faces calibrated, {args.frames} frames rendered")
    print_table(rows)


if __name__ == "__main__":
    main()
