"""Print the muscle face's acceptance figures that are not benchmarks (the tests
assert the same targets): FAPU consistency of one FAP stream on three faces, and
contact checks at full expressions and with the jaw fully open.

    .venv/bin/python scripts/report_animation.py
"""

from __future__ import annotations

import numpy as np

from studio.animation.animate import FaceAnimator
from studio.animation.checks import CollisionChecker
from studio.animation.faps import EXPRESSIONS
from studio.formats.fap_file import FapTrack
from studio.studio import Studio

#: The stream of the FAPU test: jaw, lip corners, eyelids, inner brows, cheeks.
STREAM = {3: 400, 12: 150, 13: 150, 19: 300, 20: 300, 31: 200, 32: 200, 53: 80, 54: 80}
#: (FDP, axis, sign, FAPU) of the motions compared.
MOTIONS = (("2.1", 1, -1, "MNS"), ("2.4", 1, 1, "MNS"), ("3.1", 1, -1, "IRISD"), ("4.1", 1, 1, "ENS"),
           ("8.3", 0, 1, "MW"))


def main() -> None:
    studio = Studio()
    faces = studio.random_faces(3, seed=5, sigma=3.0)
    track = FapTrack.empty(1, 25.0)
    for number, value in STREAM.items():
        track.values[:, number] = value
    print("one FAP frame " + ", ".join(f"FAP {n} = {v}" for n, v in STREAM.items()) + " on three faces")
    print("face       " + "  ".join(f"{p}.{'xyz'[a]}/{u:<5}" for p, a, _, u in MOTIONS))
    rows, animators = [], []
    for face in faces:
        animator = FaceAnimator(face.vertices)
        animators.append(animator)
        rig = animator.rig
        p0 = rig.fdps.positions(rig.rest)
        motion = rig.fdps.positions(next(animator.frames(track))) - p0
        rows.append([sign * motion[rig.fdps.index(p), a] / rig.fapu.units[u] for p, a, sign, u in MOTIONS])
        print(f"{face.name:<10} " + "  ".join(f"{v:>12.1f}" for v in rows[-1]))
    rows = np.array(rows)
    spread = np.abs(rows - rows.mean(axis=0)).max(axis=0) / np.abs(rows.mean(axis=0))
    print("largest deviation from the mean, relative: " + "  ".join(f"{v:.1%}" for v in spread)
          + f"  (target <= 10 %: {'met' if spread.max() <= 0.10 else 'NOT met'})")

    print("\ncontacts (mm beyond the rest pose's; tolerance 0.3): lips cross / lids cross / lid into eyeball / "
          "teeth ahead of closed lips")
    worst = 0.0
    for face, animator in zip(faces, animators):
        checker = CollisionChecker(animator.rig)
        cases = [(name, animator.expression(name, 63), name in ("joy", "sadness", "anger", "disgust"))
                 for name in EXPRESSIONS]
        open_track = FapTrack.empty(1, 25.0)
        open_track.values[:, 3] = 1080
        cases.append(("jaw fully open", next(animator.frames(open_track)), False))
        for name, vertices, closed in cases:
            r = checker.check(vertices, lips_closed=closed)
            worst = max(worst, r.lips_crossing_mm, r.lids_crossing_mm, r.lid_into_eyeball_mm, r.teeth_in_front_mm)
            print(f"  {face.name} {name:<15} {r.lips_crossing_mm:.2f} / {r.lids_crossing_mm:.2f} / "
                  f"{r.lid_into_eyeball_mm:.2f} / {r.teeth_in_front_mm:.2f}  {'ok' if r.ok else r.problems}")
    print(f"worst {worst:.2f} mm ({'met' if worst <= 0.3 else 'NOT met'})")


if __name__ == "__main__":
    main()
