"""The muscle face: fit to the ICT action-unit scans, deformation and rendering speed.

Run from the checkout (after the Quickstart's setup):

    .venv/bin/python benchmarks/bench_animation.py [--frames 300] [--render-frames 60]

Prints the fit table (relative residual |d_muscle - d_scan| / |d_scan| over
the face region, per action unit, with the targets), then frames per second
of the muscle deformation with spring relaxation (random muscle and joint
states on a random face) and of rendering animated 512 x 512 frames. Figures,
not pass/fail: compare within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

KEY_UNITS = {"AU27": "jawOpen", "AU12": "mouthSmile", "AU18": "mouthPucker", "AU22": "mouthFunnel",
             "AU1": "browInnerUp", "AU45": "eyeBlink"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--render-frames", type=int, default=60)
    ap.add_argument("--skip-fit", action="store_true", help="speed figures only")
    args = ap.parse_args()

    from studio.animation.fit import fit_action_units, fit_table
    from studio.animation.rig import FaceRig
    from studio.studio import Studio

    print(f"Face Studio animation benchmark - {platform.node()}, {os.cpu_count()} CPUs, "
          f"renderer {os.environ.get('PYOPENGL_PLATFORM', 'egl')}")
    t = time.perf_counter()
    fits = [] if args.skip_fit else fit_action_units()
    if fits:
        print(fit_table(fits))
        res = {f.unit.au: f.residual for f in fits}
        median = float(np.median(list(res.values())))
        print(f"target: median <= 0.35 -> {median:.3f} ({'met' if median <= 0.35 else 'NOT met'})")
        for au, label in KEY_UNITS.items():
            print(f"target: {label:<12} ({au}) <= 0.40 -> {res[au]:.3f} ({'met' if res[au] <= 0.4 else 'NOT met'})")
        print(f"(fit took {time.perf_counter() - t:.0f} s)")

    studio = Studio()
    face = studio.random_faces(1, seed=3, sigma=2.0)[0]
    t = time.perf_counter()
    rig = FaceRig(face.vertices)
    build = time.perf_counter() - t
    rng = np.random.default_rng(1)
    lo, hi = rig.bounds
    states = []
    for _ in range(args.frames):
        st = rig.neutral()
        st.contractions = rng.uniform(lo, hi) * (rng.random(len(lo)) < 0.3)
        st.jaw_open = rng.uniform(0, 0.4)
        st.lid_close = rng.uniform(0, 1, 4)
        st.eye_yaw, st.eye_pitch = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.2, 0.2, 2)
        states.append(st)
    rig.deform(states[0])
    t = time.perf_counter()
    for st in states:
        rig.deform(st)
    fps = len(states) / (time.perf_counter() - t)
    print(f"rig build per face (muscle fields, spring factorisation, relaxed bases): {build:.2f} s")
    print(f"muscle deformation + spring relaxation + joints, full face: {fps:.0f} frames/s "
          f"(target >= 300, ratio {fps / 300:.2f})")
    # relaxing each frame from scratch instead (for comparison: the sheet solve itself)
    d = rig.muscle_field(rig.muscles[0])[0]
    t = time.perf_counter()
    for _ in range(20):
        rig.sheet.relax(d)
    print(f"(one spring-sheet solve from scratch: {(time.perf_counter() - t) / 20 * 1e3:.1f} ms)")

    renderer = studio.renderer
    verts = [rig.deform(st) for st in states[: args.render_frames]]
    for antialias, label in ((False, "draft, no multisampling"), (True, "--antialias, 4x MSAA")):
        renderer.render(verts[0], "front", 512, antialias=antialias)
        t = time.perf_counter()
        for v in verts:
            renderer.render(v, "front", 512, antialias=antialias)
        rfps = len(verts) / (time.perf_counter() - t)
        print(f"rendering 512x512 stills of animated frames ({label}): {rfps:.1f} frames/s "
              f"(target >= 20, ratio {rfps / 20:.2f})")
    # what the clip jobs use: a frame sequence, drawn on the GL thread while this one deforms
    with renderer.sequence("front", 512) as seq:
        seq.render(verts[0])
        t = time.perf_counter()
        for _ in seq.frames(iter(verts)):
            pass
        rfps = len(verts) / (time.perf_counter() - t)
    print(f"rendering animated 512x512 frames (frame sequence, the animate and speak default): "
          f"{rfps:.1f} frames/s (target >= 20, ratio {rfps / 20:.2f})")


if __name__ == "__main__":
    main()
