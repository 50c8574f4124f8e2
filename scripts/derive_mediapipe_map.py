"""Derive ``generic_face/landmarks_mediapipe.toml``: which MediaPipe Face Mesh
points stand for each of the 68 landmarks.

The ground truth is the ICT Face Model's own 68 landmark vertices: random
identities with mild expressions are rendered from several angles, MediaPipe
runs on each picture, and for every landmark the dense point (or the midpoint
of two) with the smallest mean distance to the projected landmark vertex,
over all pictures, in units of the outer-eye-corner distance, is kept.

    .venv/bin/python scripts/derive_mediapipe_map.py [--faces 24] [--write]
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from studio.photo.detect import _binary_graph_workaround
from studio.photo.landmark_maps import FORMAT as LANDMARK_MAP_FORMAT
from studio.render.renderer import View
from studio.studio import Studio

VIEWS = [View("v", yaw, pitch) for yaw, pitch in ((0, 0), (-20, 0), (20, 0), (0, -10), (0, 10), (-12, 6), (12, -6))]
EXPRESSIONS = ("jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp", "eyeBlink_L")
SIZE = 768


def samples(studio: Studio, faces: int, rng):
    """(dense (478, 2), truth (68, 2)) pairs from renders."""
    from mediapipe.python import solution_base

    _binary_graph_workaround(solution_base)
    from mediapipe.python.solutions import face_mesh

    mesh = studio.mesh
    names = list(mesh.expression_names)
    deltas = mesh.expression_deltas
    out = []
    with face_mesh.FaceMesh(static_image_mode=True, max_num_faces=1, refine_landmarks=True) as fm:
        for face in studio.random_faces(faces, seed=424242, sigma=2.0):
            v = face.vertices.copy()
            for name in EXPRESSIONS:
                if name in names and rng.random() < 0.4:
                    v = v + rng.uniform(0.1, 0.5) * deltas[names.index(name)]
            for view in VIEWS:
                r = studio.renderer.render(v, view, SIZE)
                res = fm.process(r.color)
                if not res.multi_face_landmarks:
                    continue
                dense = np.array([(p.x * SIZE, p.y * SIZE) for p in res.multi_face_landmarks[0].landmark])
                truth, _ = r.project(v[mesh.landmarks68])
                out.append((dense, truth))
    return out


def derive(pairs) -> tuple[list[list[int]], list[list[float]], np.ndarray]:
    dense = np.stack([d for d, _ in pairs])  # (n, 478, 2)
    truth = np.stack([t for _, t in pairs])  # (n, 68, 2)
    iod = np.linalg.norm(truth[:, 36] - truth[:, 45], axis=1)[:, None]
    indices, weights, errors = [], [], []
    for k in range(68):
        d1 = (np.linalg.norm(dense - truth[:, k:k + 1], axis=2) / iod).mean(axis=0)  # (478,)
        best = [int(j) for j in np.argsort(d1)[:12]]
        choice, err = [best[0]], float(d1[best[0]])
        for a, b in itertools.combinations(best, 2):
            mid = 0.5 * (dense[:, a] + dense[:, b])
            e = float((np.linalg.norm(mid - truth[:, k], axis=1) / iod[:, 0]).mean())
            if e < err - 0.002:  # a pair only where it clearly helps
                choice, err = [a, b], e
        indices.append(choice)
        weights.append([1.0 / len(choice)] * len(choice))
        errors.append(err)
    return indices, weights, np.array(errors)


HEADER = """# MediaPipe Face Mesh (478 points with refined irises) -> the 68-point
# iBUG / Multi-PIE landmarks, as the ICT Face Model places them.
#
# Made by scripts/derive_mediapipe_map.py ({n} renders of random ICT faces
# with mild expressions from 7 angles): for each landmark, the MediaPipe
# point, or the mean of two, closest on average to the projected ICT landmark
# vertex. `error` is that mean distance in units of the outer-eye-corner
# distance (points 36-45). Indices are 0-based; "left/right" follows the
# 68-point scheme (points 0-16 run from the subject's right to left).

""" + LANDMARK_MAP_FORMAT.header()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=24)
    ap.add_argument("--write", action="store_true", help="write generic_face/landmarks_mediapipe.toml")
    args = ap.parse_args()
    studio = Studio()
    pairs = samples(studio, args.faces, np.random.default_rng(5))
    indices, weights, errors = derive(pairs)
    print(f"{len(pairs)} renders; mean error {errors.mean():.4f}, worst {errors.max():.4f} (point {errors.argmax()})")
    text = HEADER.format(n=len(pairs))
    for k, (i, w, e) in enumerate(zip(indices, weights, errors)):
        text += f"\n[[point]]\nindex = {k}\nmediapipe = {i}\nweights = {w}\nerror = {e:.4f}\n"
    if args.write:
        from studio.base.atomic import write_bytes_atomic
        from studio.base.paths import generic_face_dir

        path = write_bytes_atomic(generic_face_dir() / "landmarks_mediapipe.toml", text.encode())
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
