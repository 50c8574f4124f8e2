"""Print the foundation's acceptance figures (the tests assert the same targets).

    .venv/bin/python scripts/report_foundation.py
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import numpy as np

from studio.calibration.untangle import flipped_triangles
from studio.jobs import random
from studio.population.database import identity_heads
from studio.studio import Studio


def main() -> None:
    s = Studio()
    mesh, cal = s.mesh, s.calibrator
    faces = s.random_faces(100, seed=11, sigma=3.0)
    results = [cal.calibrate(f.fdps) for f in faces]
    err = np.array([r.fdp_error_mm for r in results])
    print(f"calibration, 100 random FDP sets (k=3): max FDP error {err.max():.4f} mm "
          f"(worst point {s.feature_points.ids[int(err.max(axis=0).argmax())]}), mean {err.mean():.4f} mm")

    db = s.database
    heads = identity_heads(db.coefficients[:100])
    face = slice(*mesh.groups["face"])
    stage_a = np.array([np.linalg.norm(cal.calibrate(db.fdps[k], stages="a").vertices[face] - heads[k][face],
                                       axis=1).mean() for k in range(100)])
    print(f"stage (a) alone, 100 database faces: mean vertex error over the face region "
          f"{stage_a.mean():.3f} mm (worst face {stage_a.max():.3f} mm)")

    flips = [len(flipped_triangles(r.vertices, mesh.vertices, mesh.triangles)) for r in results]
    print(f"flipped triangles on the 100 random faces: {sum(flips)} (most on one face: {max(flips)})")
    worst = 0.0
    for part in s.parts:
        t = mesh.triangles[np.isin(mesh.triangles, part.vertices).all(axis=1)]
        e = np.unique(np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1), axis=0)
        rest = np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)
        for r in results:
            now = np.linalg.norm(r.vertices[e[:, 0]] - r.vertices[e[:, 1]], axis=1)
            worst = max(worst, float(np.abs(now / rest - 1).max()))
    print(f"rigid parts (eyeballs, teeth+gums+tongue): max edge-length change {worst:.2e} (relative)")

    with tempfile.TemporaryDirectory() as tmp:
        digests = []
        for run in ("a", "b"):
            out = Path(tmp) / run
            random.run(s, random.RandomRequest(out, 3, seed=5, sigma=3.0, size=128))
            digests.append({str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
                            for p in sorted(out.rglob("*")) if p.is_file()})
        same = digests[0] == digests[1]
        print(f"determinism: two runs of seed 5 wrote {len(digests[0])} files, byte-identical: {same}")


if __name__ == "__main__":
    main()
