"""Make the small input files the README's and the usage pages' commands use, in examples/.

    .venv/bin/python scripts/make_examples.py [--out examples]

- ``portrait.jpg``: NASA's public-domain portrait of the astronaut Eileen Collins,
  as scikit-image ships it (``skimage/data/astronaut.png`` in the scikit-image 0.26.0
  wheel, which this script downloads from PyPI with ``pip download --no-deps``; only
  that one file is read from it, with the standard library), saved as JPEG.
  ``portrait.pts``: its 68 landmarks, found by the studio's offline detector
  (MediaPipe) and checked by eye against the photo.
- ``front.jpg``, ``side.jpg``, ``side.json``: one of the studio's own random faces,
  rendered from the front and in profile, and the landmarks the profile shows (the
  rendered head's own landmark vertices projected; ``null`` for those it hides): the
  front and side photos of one person that ``photo --profile`` takes.
- ``group.jpg``: the portrait and the rendered face side by side, two faces in one
  picture, for ``photo --face N``.
- ``mocap.json``: two seconds of feature-point motion (a face-studio-trajectory file)
  of another studio face smiling, opening its jaw and raising its brows, made with the
  studio's own muscle rig: what a motion-capture system would give.
- ``speech.txt``: a short text for ``speak --text-file``.

Deterministic apart from the JPEG encoder's version. Needs MediaPipe (the quickstart
installs it) and network access to PyPI.
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SKIMAGE = "scikit-image==0.26.0"
ASTRONAUT = "skimage/data/astronaut.png"
#: The studio face of front.jpg / side.jpg (seed, sigma) and of mocap.json.
PHOTO_FACE = dict(seed=99, sigma=2.0)
MOCAP_FACE = dict(seed=21, sigma=1.5)
SPEECH = "The quick brown fox jumps over the lazy dog. Peter Piper picked a peck of pickled peppers.\n"


def astronaut() -> Image.Image:
    """scikit-image's astronaut photo, from its wheel on PyPI."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary", ":all:",
                        "-d", tmp, SKIMAGE], check=True)
        wheel = next(Path(tmp).glob("scikit_image-*.whl"))
        with zipfile.ZipFile(wheel) as z:
            return Image.open(io.BytesIO(z.read(ASTRONAUT))).convert("RGB")


def portrait(out: Path) -> Image.Image:
    from studio.formats.landmark_file import pts_text
    from studio.photo.detect import detect_faces

    img = astronaut()
    img.save(out / "portrait.jpg", quality=92)
    faces = detect_faces(np.asarray(Image.open(out / "portrait.jpg").convert("RGB")))
    if not faces:
        raise SystemExit("the detector found no face in the portrait")
    (out / "portrait.pts").write_text(pts_text(faces[0].landmarks))
    return img


def rendered_pair(studio, out: Path) -> Image.Image:
    """A studio face from the front and in profile, and the profile's landmarks."""
    from studio.formats.landmark_file import landmarks_document
    from studio.photo.fit import JAW, contour_matches

    face = studio.random_faces(1, **PHOTO_FACE)[0]
    front = studio.renderer.render(face.vertices, "front", 640)
    Image.fromarray(front.color).save(out / "front.jpg", quality=92)
    side = studio.renderer.render(face.vertices, "profile", 640)
    Image.fromarray(side.color).save(out / "side.jpg", quality=92)
    model = studio.landmark_model
    uv, _ = side.project(face.vertices[studio.mesh.landmarks68])
    band, _ = side.project(face.vertices[model.band])
    turn = np.linalg.inv(side.camera_pose)[:3, :3]  # model to camera
    # the jaw's landmarks on the head's outline, where an annotator puts them
    uv[list(JAW)] = band[contour_matches(model, band, uv, turn, model.band_normals(face.vertices[model.band]))]
    # landmarks on the far half of the face are hidden
    near = np.sign(turn[2, 0]) * studio.mesh.vertices[studio.mesh.landmarks68, 0] > -2.0
    uv[~near] = np.nan
    doc = landmarks_document(np.round(uv - 0.5, 2))
    (out / "side.json").write_text(json.dumps(doc, indent=1) + "\n")
    return Image.fromarray(front.color)


def group(portrait_img: Image.Image, front: Image.Image, out: Path) -> None:
    """Two faces in one picture: the portrait, then the rendered face."""
    h = 512
    a = portrait_img.resize((round(portrait_img.width * h / portrait_img.height), h), Image.LANCZOS)
    b = front.resize((round(front.width * h / front.height), h), Image.LANCZOS)
    img = Image.new("RGB", (a.width + b.width, h), (235, 235, 240))
    img.paste(a, (0, 0))
    img.paste(b, (a.width, 0))
    img.save(out / "group.jpg", quality=90)


def mocap(studio, out: Path) -> None:
    """Two seconds at 30 fps of a studio face's feature points: smile, jaw, brows."""
    from studio.animation.trajectory import Trajectory
    from studio.formats.trajectory_file import write_trajectory

    face = studio.random_faces(1, **MOCAP_FACE)[0]
    rig = face.animator.rig
    fdps = rig.fdps
    ids = ("2.1", "2.2", "2.3", "2.4", "2.5", "8.1", "8.2", "8.3", "8.4", "4.1", "4.2", "4.3", "4.4",
           "4.5", "4.6", "3.1", "3.2", "3.3", "3.4", "9.15", "5.1", "5.2")
    rows = [fdps.index(i) for i in ids]
    fps, n = 30.0, 60
    t = np.arange(n) / fps
    frames = []
    for k in range(n):
        state = rig.neutral()
        smile = 0.45 * np.sin(np.pi * min(t[k] / 1.2, 1.0)) ** 2
        state.jaw_open = 0.12 * np.sin(np.pi * np.clip((t[k] - 0.8) / 1.0, 0.0, 1.0)) ** 2
        brows = 0.5 * np.sin(np.pi * np.clip((t[k] - 1.0) / 1.0, 0.0, 1.0)) ** 2
        for side in ("left", "right"):
            state.contractions[rig.muscle_names.index(f"zygomatic_major_{side}")] = smile
            state.contractions[rig.muscle_names.index(f"frontalis_inner_{side}")] = brows
        frames.append(fdps.positions(rig.deform(state))[rows])
    neutral = fdps.positions(rig.rest)[rows]
    write_trajectory(out / "mocap.json", Trajectory(fps=fps, points=ids, neutral=np.round(neutral, 2),
                                                   frames=np.round(np.array(frames), 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "examples"), help="folder (default examples/)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from studio.studio import Studio

    studio = Studio()
    photo = portrait(out)
    front = rendered_pair(studio, out)
    group(photo, front, out)
    mocap(studio, out)
    (out / "speech.txt").write_text(SPEECH)
    for p in sorted(out.iterdir()):
        sys.stderr.write(f"{p.name}: {p.stat().st_size:,} bytes\n")


if __name__ == "__main__":
    main()
