"""Crowds at scale (issue 8): throughput, growth with N, scaling with workers.

    .venv/bin/python benchmarks/bench_crowd.py [--full 10000] [--scaling 1000] [--skip-100k]

- 10,000 faces with every output (FDP file, GLB mesh, 128² thumbnail) on a
  LocalCluster of 2 workers: wall time, of which planning, starting the
  workers and making the shards;
- FDP files only at 1,000, 10,000 and 100,000 faces: time per face at each
  size (linear growth: the ratios stay near 1);
- the same 1,000 full faces on 1 and on 2 workers: the shards' making time
  and the speed-up (target >= 1.7x on this 2-core machine);
- every run is checked afterwards: N unique faces, every file matching its
  checksum, no temporary files.

All runs use a minimum Mahalanobis distance of 3 SD between faces. Needs
about 13 GB of free disk for the 10,000 GLBs (deleted afterwards); takes
about 15 minutes.
"""

from __future__ import annotations

import argparse
import platform
import resource
import shutil
import tempfile
import time
from pathlib import Path

from report import print_table

MIN_DISTANCE = 3.0


def main() -> None:
    from studio.jobs.crowd import run_crowd, verify_crowd
    from studio.studio import Studio

    ap = argparse.ArgumentParser()
    ap.add_argument("--full", type=int, default=10_000, help="faces with every output")
    ap.add_argument("--scaling", type=int, default=1_000, help="faces of the 1 vs 2 workers runs")
    ap.add_argument("--skip-100k", action="store_true", help="FDP-only growth at 1k and 10k only")
    args = ap.parse_args()
    print(f"Face Studio crowd benchmark - {platform.node()}, Python {platform.python_version()}")
    studio = Studio()
    root = Path(tempfile.mkdtemp(prefix="crowd-bench-"))
    rows = []

    def run(name, count, formats, workers=2, shard_size=100):
        out = root / name
        t = time.perf_counter()
        result = run_crowd(studio, out, count, seed=2026, min_distance=MIN_DISTANCE, formats=formats,
                           workers=workers, shard_size=shard_size)
        wall = time.perf_counter() - t
        faces, problems = verify_crowd(out)
        if faces != count or problems:
            raise SystemExit(f"{name}: {faces} faces, problems: {problems[:3]}")
        shutil.rmtree(out)
        return result, wall

    try:
        r, wall = run("full", args.full, ("fdp", "glb", "png"))
        rows.append((f"{args.full:,} faces, FDP + GLB + 128² thumbnail, 2 workers: wall", f"{wall:.0f} s", "-",
                     "-"))
        rows.append(("  of which planning / starting workers / making shards",
                     f"{r.plan_s:.1f} / {r.startup_s:.1f} / {r.making_s:.0f} s", "-", "-"))
        rows.append(("  faces per second while making; closest pair", f"{args.full / r.making_s:.1f}; "
                     f"{r.closest_pair:.2f} SD", "-", "-"))

        sizes = (1_000, 10_000) if args.skip_100k else (1_000, 10_000, 100_000)
        per_face = []
        for n in sizes:
            r, wall = run(f"fdp{n}", n, ("fdp",), shard_size=1_000)
            per_face.append(wall / n)
            rows.append((f"{n:,} faces, FDP files only, 2 workers: wall (plan / making)",
                         f"{wall:.1f} s ({r.plan_s:.1f} / {r.making_s:.1f})", "-", "-"))
        growth = "; ".join(f"{per_face[k + 1] / per_face[k]:.2f}" for k in range(len(per_face) - 1))
        rows.append(("  time per face: " + " / ".join(f"{p * 1e3:.2f}" for p in per_face) + " ms; ratios",
                     growth, "≈ 1 (linear)", "-"))

        making = {}
        for workers in (1, 2):
            r, wall = run(f"w{workers}", args.scaling, ("fdp", "glb", "png"), workers=workers, shard_size=50)
            making[workers] = r.making_s
            rows.append((f"{args.scaling:,} full faces on {workers} worker(s): making shards (wall)",
                         f"{r.making_s:.1f} s ({wall:.1f})", "-", "-"))
        speedup = making[1] / making[2]
        rows.append(("  speed-up from 1 to 2 workers", f"{speedup:.2f}x", ">= 1.7x", f"{speedup / 1.7:.2f}"))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        rows.append(("peak resident memory of the driver process", f"{peak:.0f} MB", "-", "-"))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print_table(rows)


if __name__ == "__main__":
    main()
