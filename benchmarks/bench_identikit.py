"""The identikit: accuracy, plausibility, shape categories and slider latency.

Run from the checkout (after the Quickstart's setup):

    .venv/bin/python benchmarks/bench_identikit.py [--requests 200] [--trials 200] [--changes 50] [--seed 7]

Figures:

- accuracy: seeded random requests of 1-5 sliders (each by position, uniform
  in 2..98 % of the population's range, or by the value there); how many are
  met within 2 % of each measure's range, on the FDP set the solver writes and
  on the calibrated mesh's own feature points (and whether every miss on the
  mesh is reported), the worst errors, and the median Mahalanobis distance of
  the faces against the database's 90th percentile;
- categories: random face_shape and/or chin_shape choices with 0-2 sliders;
  the share of faces classified as chosen;
- latency: "slider change -> new calibrated mesh", i.e. ``Studio.identikit``
  after one slider of the previous request moved, including the calibration
  of the dense mesh (``face.vertices``), on which it checks the requests:
  dragged by a few % (what the app sees; the target) and jumped anywhere (the
  worst case), and the calibration's share (timed again alone);
- solve time: the solver alone, over every request above.

Each figure is printed with its target and the ratio measured / target (> 1
is better than the target for counts and shares, < 1 for times and
distances). Figures, not pass/fail: the machine is shared and timings are
noisy, so compare within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from report import print_table

#: A slider is met when within this share of its population range.
ACCURACY = 0.02
#: "slider change -> new calibrated mesh" target, seconds.
LATENCY_TARGET = 0.030
#: Share of category requests to be classified as chosen.
CATEGORY_TARGET = 0.95


def random_sliders(space, rng, count: int) -> tuple[dict, dict]:
    """``count`` distinct sliders, each by position (2..98 %) or by value: (positions, values)."""
    positions, values = {}, {}
    for name in rng.choice(space.rules.slider_names, size=count, replace=False):
        name, p = str(name), float(rng.uniform(2.0, 98.0))
        if rng.random() < 0.5:
            positions[name] = p
        else:
            values[name] = space.value_at(name, p)
    return positions, values


def timed_solve(space, request, times: list[float]):
    """Solve a request, appending the solve time to ``times``."""
    from studio.generators.identikit import solve_identikit

    t = time.perf_counter()
    result = solve_identikit(space, request)
    times.append(time.perf_counter() - t)
    return result


def accuracy(studio, space, rng, n: int, solve_times: list[float]) -> list[tuple]:
    """Random slider requests, measured on the FDP set the solver writes and on the
    calibrated mesh's own feature points: rows of (figure, measured, target, ratio)."""
    from studio.generators.identikit import check_on_mesh, check_request

    met, worst, distances, reported = 0, 0.0, [], 0
    mesh_met, mesh_worst, silent, told = 0, 0.0, 0, 0
    fdps = studio.feature_points
    for _ in range(n):
        positions, values = random_sliders(space, rng, int(rng.integers(1, 6)))
        request = check_request(space, values, positions)
        result = timed_solve(space, request, solve_times)
        errors = [abs(float(space.measure(result.points, k)) - v) / space.range(k) for k, v in request.values.items()]
        met += max(errors) <= ACCURACY
        reported += result.ok
        worst = max(worst, max(errors))
        distances.append(result.mahalanobis)
        # the head the user gets: its feature points, and what the identikit reports of them
        on_mesh = fdps.positions(studio.calibrator.calibrate(result.points).vertices)
        mesh_errors = {k: abs(float(space.measure(on_mesh, k)) - v) / space.range(k) for k, v in request.values.items()}
        unmet = {u.name for u in check_on_mesh(space, request, on_mesh)}
        mesh_met += max(mesh_errors.values()) <= ACCURACY
        mesh_worst = max(mesh_worst, max(mesh_errors.values()))
        silent += any(e > ACCURACY and k not in unmet for k, e in mesh_errors.items())
        told += bool(unmet)
    median, p90 = float(np.median(distances)), float(np.percentile(space.database_mahalanobis, 90))
    return [
        (f"requests met within {ACCURACY:.0%} of range (FDP set)", f"{met} / {n}", f"{n} / {n}", f"{met / n:.2f}"),
        ("requests the solver reports fully met", f"{reported} / {n}", "-", "-"),
        ("worst slider error (% of range, FDP set)", f"{100 * worst:.2g} %", f"<= {100 * ACCURACY:.0f} %",
         f"{worst / ACCURACY:.3f}"),
        (f"requests met within {ACCURACY:.0%} on the calibrated mesh", f"{mesh_met} / {n}", "-", "-"),
        ("  the others reported unmet, with the mesh's value", f"{told} / {n - mesh_met}", "all", "-"),
        ("  misses on the mesh not reported", f"{silent}", "0", "-"),
        ("worst slider error on the calibrated mesh (% of range)", f"{100 * mesh_worst:.2g} %", "-", "-"),
        ("median Mahalanobis of the faces", f"{median:.2f}", f"<= {p90:.2f}", f"{median / p90:.2f}"),
    ]


def categories(space, rng, n: int, solve_times: list[float]) -> list[tuple]:
    """Random face- and chin-shape choices with 0-2 sliders: rows of (figure, measured, target, ratio)."""
    from studio.generators.identikit import check_request

    descriptors = space.rules.descriptors
    classified, all_met = 0, 0
    for _ in range(n):
        which = [d for d in descriptors if rng.random() < 0.5] or [descriptors[int(rng.integers(len(descriptors)))]]
        chosen = {d.name: str(rng.choice(d.choice_names)) for d in which}
        positions, values = random_sliders(space, rng, int(rng.integers(0, 3)))
        result = timed_solve(space, check_request(space, values, positions, chosen), solve_times)
        classified += all(space.label(result.points, k) == v for k, v in chosen.items())
        all_met += result.ok
    return [
        ("category requests classified as chosen", f"{100 * classified / n:.1f} %", f">= {CATEGORY_TARGET:.0%}",
         f"{classified / n / CATEGORY_TARGET:.2f}"),
        ("category requests fully met (with sliders)", f"{all_met} / {n}", "-", "-"),
    ]


def latency(studio, space, rng, changes: int, drag: bool) -> list[tuple]:
    """One slider of the previous request moves, to a new calibrated mesh.

    ``drag``: the slider moves by 0.5..5 % of its range from where it was
    (a user dragging it); otherwise it jumps to a random position in 5..95 %
    (the worst case: extreme mixes the solver must work hard for).
    """
    positions = {name: 50.0 for name in ("nose_length", "face_width", "mouth_width", "eye_separation")}
    shapes = {"face_shape": "oval"}
    _ = studio.identikit(positions=positions, categories=shapes).vertices  # warm: operators, caches
    times, calibrating, unmet, folded = [], [], 0, 0
    for _k in range(changes):
        name = str(rng.choice(list(positions)))
        if drag:
            step = float(rng.uniform(0.5, 5.0)) * (1 if rng.random() < 0.5 else -1)
            new = float(np.clip(positions[name] + step, 5.0, 95.0))
        else:
            new = float(rng.uniform(5.0, 95.0))
        positions = {**positions, name: new}
        t = time.perf_counter()
        face = studio.identikit(positions=positions, categories=shapes)
        _ = face.vertices  # the dense calibrated mesh (Studio.identikit calibrates it to check the requests)
        t_done = time.perf_counter()
        times.append(t_done - t)
        t_cal = time.perf_counter()
        studio.calibrator.calibrate(face.fdps)  # the calibration alone, again
        calibrating.append(time.perf_counter() - t_cal)
        unmet += bool(face.provenance.unmet)
        folded += face.calibration.folds_left > 0
    median, p90 = float(np.median(times)), float(np.percentile(times, 90))
    how = "drag" if drag else "jump"
    return [
        (f"slider {how} -> calibrated mesh (median)", f"{median * 1e3:.1f} ms", f"<= {LATENCY_TARGET * 1e3:.0f} ms",
         f"{median / LATENCY_TARGET:.2f}"),
        (f"slider {how} -> calibrated mesh (p90)", f"{p90 * 1e3:.1f} ms", "-", "-"),
        ("  of which the calibration (median / p90)",
         f"{np.median(calibrating) * 1e3:.1f} / {np.percentile(calibrating, 90) * 1e3:.1f} ms", "-", "-"),
        (f"  changes (of {changes}, 4 sliders + face_shape) with unmet requests", f"{unmet}", "-", "-"),
        ("  changes whose mesh keeps folded triangles", f"{folded}", "0", "-"),
    ]


def solve_rows(times: list[float]) -> list[tuple]:
    t = np.array(times) * 1e3
    return [(f"solve time alone, {len(t)} requests (median)", f"{np.median(t):.1f} ms", "-", "-"),
            ("solve time alone (p90)", f"{np.percentile(t, 90):.1f} ms", "-", "-"),
            ("solve time alone (max)", f"{t.max():.1f} ms", "-", "-")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=200, help="random slider requests (default 200)")
    ap.add_argument("--trials", type=int, default=200, help="random category requests (default 200)")
    ap.add_argument("--changes", type=int, default=50, help="slider changes timed (default 50)")
    ap.add_argument("--seed", type=int, default=7, help="seed of the random requests (default 7)")
    args = ap.parse_args()

    from studio.studio import Studio

    t0 = time.perf_counter()
    studio = Studio()
    space = studio.identikit_space
    studio.calibrator.operator(), studio.calibrator.fitter, studio.calibrator.untangler
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    solve_times: list[float] = []
    rows = accuracy(studio, space, rng, args.requests, solve_times)
    rows += categories(space, rng, args.trials, solve_times)
    rows += latency(studio, space, rng, args.changes, drag=True)
    rows += latency(studio, space, rng, args.changes, drag=False)
    rows += solve_rows(solve_times)

    print(f"Face Studio identikit benchmark - {platform.node()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}")
    print(f"one-time setup (data, database of {len(space.database_points)}, PCA, identikit space, calibrator): "
          f"{setup:.1f} s; {studio.model.n_components} PCA components, {len(space.rules.sliders)} sliders; "
          f"seed {args.seed}")
    print_table(rows)


if __name__ == "__main__":
    main()
