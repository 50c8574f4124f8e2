"""Fuzz every parser of the studio (see tests/fuzzing.py).

    .venv/bin/python scripts/fuzz.py [--cases 10000] [--target fdp --target fap ...] [--list]

Prints, per target, the cases run, how many were accepted and rejected
(with a one-line StudioError) and the crashes: any other exception, or a
rejection without a one-line message. Crashing inputs are saved under
``fuzz_crashes/`` to become regression tests. Exit code 1 if anything crashed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from fuzzing import run_all, targets  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=10_000, help="cases per target (default 10,000)")
    ap.add_argument("--target", action="append", help="only this target (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the targets")
    args = ap.parse_args()
    if args.list:
        for t in targets():
            print(t.name)
        return 0
    crashed = 0
    print(f"{'target':22s} {'cases':>7s} {'accepted':>9s} {'rejected':>9s} {'crashes':>8s} {'time':>7s}")
    for name in [t.name for t in targets() if not args.target or t.name in args.target]:
        t0 = time.perf_counter()
        (outcome,) = run_all(args.cases, [name])
        took = time.perf_counter() - t0
        print(f"{name:22s} {outcome.cases:7d} {outcome.accepted:9d} {outcome.rejected:9d} "
              f"{len(outcome.crashes):8d} {took:6.0f}s", flush=True)
        for k, (what, data) in enumerate(outcome.crashes[:20]):
            crashed += 1
            folder = Path("fuzz_crashes")
            folder.mkdir(exist_ok=True)
            (folder / f"{name}_{k}.bin").write_bytes(data)
            print(f"    crash {k}: {what}")
    return 1 if crashed else 0


if __name__ == "__main__":
    sys.exit(main())
