"""Expression transfer and blendshape export: agreement and cost.

    .venv/bin/python benchmarks/bench_expressions.py [--faces 20]

On the first ``--faces`` database faces:

- agreement of the two ways to show a basic expression: the ICT scans as
  FAPU-scaled displacements and the muscle rig driven by the same action
  units — the cosine between their feature-point displacements, and the
  ratio of their sizes (displacement / muscles), per expression over the faces;
- the FAPU scale field's range over the faces (how much the transfer adapts);
- the time to build a face's transfer field, to show one mix, to build its
  66 blendshapes and to write their GLB, and the GLB's size;
- with Node.js and ``npm install --prefix tools``: the Khronos glTF
  validator's errors and warnings on the GLBs.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from report import print_table

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=20)
    args = ap.parse_args()
    from studio.animation.faps import EXPRESSIONS
    from studio.studio import Studio

    studio = Studio()
    db, pos = studio.database, studio.feature_points.positions
    print(f"Face Studio expression benchmark - {platform.node()}, Python {platform.python_version()}")
    cos = {e: [] for e in EXPRESSIONS}
    size = {e: [] for e in EXPRESSIONS}
    t_field, t_mix, t_shapes, t_glb, nbytes, lo, hi = [], [], [], [], [], [], []
    folder = Path(tempfile.mkdtemp())
    files = []
    for i in range(args.faces):
        face = studio.face_from_fdps(db.fdps[i], name=f"db{i}")
        face.vertices  # the calibration is not what is timed
        t = time.perf_counter()
        field = face.expression_transfer.field
        t_field.append(time.perf_counter() - t)
        lo.append(field.min())
        hi.append(field.max())
        rest = pos(face.vertices)
        for e in EXPRESSIONS:
            t = time.perf_counter()
            v = face.expression_mix({e: 1.0})
            t_mix.append(time.perf_counter() - t)
            d = pos(v) - rest
            m = pos(face.expression_mix({e: 1.0}, "muscles")) - rest
            cos[e].append(float((d * m).sum() / np.linalg.norm(d) / np.linalg.norm(m)))
            size[e].append(float(np.linalg.norm(d) / np.linalg.norm(m)))
        t = time.perf_counter()
        face.blendshapes()
        t_shapes.append(time.perf_counter() - t)
        from studio.jobs.blendshapes import BlendshapesRequest, run as write_blendshapes

        t = time.perf_counter()
        path = write_blendshapes(studio, BlendshapesRequest(face, folder / f"db{i}.glb")).path
        t_glb.append(time.perf_counter() - t)
        nbytes.append(path.stat().st_size)
        if i < 5:
            files.append(path)
        else:
            path.unlink()
        face.release()
    rows = []
    for e in EXPRESSIONS:
        rows.append((f"{e}: cosine scans vs muscles (median; min)", f"{np.median(cos[e]):.3f}; {min(cos[e]):.3f}",
                     "-", "-"))
        rows.append((f"{e}: size scans / muscles (median)", f"{np.median(size[e]):.2f}", "-", "-"))
    rows += [("FAPU scale field over the faces (min; max)", f"{min(lo):.2f}; {max(hi):.2f}", "-", "-"),
             ("time: a face's transfer field (median)", f"{np.median(t_field) * 1e3:.0f} ms", "-", "-"),
             ("time: one expression mix (median)", f"{np.median(t_mix) * 1e3:.0f} ms", "-", "-"),
             ("time: a face's 66 blendshapes (median)", f"{np.median(t_shapes):.2f} s", "-", "-"),
             ("time: writing the blendshape GLB (median)", f"{np.median(t_glb):.2f} s", "-", "-"),
             ("blendshape GLB size (median)", f"{np.median(nbytes) / 1e6:.1f} MB", "-", "-")]
    validator = ROOT / "tools" / "gltf_validate.js"
    if shutil.which("node") and (ROOT / "tools" / "node_modules" / "gltf-validator").is_dir():
        done = subprocess.run(["node", str(validator), *map(str, files)], capture_output=True, text=True)
        reports = [json.loads(line) for line in done.stdout.splitlines()]
        errors, warnings = sum(r["errors"] for r in reports), sum(r["warnings"] for r in reports)
        rows.append((f"glTF validator on {len(reports)} GLBs: errors; warnings", f"{errors}; {warnings}", "0; 0",
                     "-"))
    else:
        rows.append(("glTF validator", "not installed (npm install --prefix tools)", "-", "-"))
    shutil.rmtree(folder, ignore_errors=True)
    print_table(rows)


if __name__ == "__main__":
    main()
