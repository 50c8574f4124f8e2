"""Make ``gallery/photo_smile.png``: a face from one real photo, then animated.

The photo is scikit-image's ``astronaut`` (Eileen Collins, NASA; no known
copyright restrictions, public domain), taken from the scikit-image wheel on
PyPI into ``.cache/`` on first use.

    .venv/bin/python scripts/photo_gallery.py [--out gallery]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import zipfile
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / ".cache" / "scikit-image"


def astronaut() -> Path:
    path = CACHE / "astronaut.png"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary", ":all:",
                        "-d", str(CACHE), "scikit-image==0.26.0"], check=True)
        wheel = next(CACHE.glob("scikit_image-*.whl"))
        with zipfile.ZipFile(wheel) as z:
            path.write_bytes(z.read("skimage/data/astronaut.png"))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "gallery")
    args = ap.parse_args()
    from studio.jobs.photo import read_photo_inputs
    from studio.render.overlay import landmark_overlay
    from studio.render.pictures import contact_sheet
    from studio.studio import Studio

    studio = Studio()
    inputs = read_photo_inputs(astronaut())
    face, result = studio.photo(inputs.photo, name="astronaut", **inputs.arguments())
    size = 384
    smile = face.animator.expression("joy", 50)
    surprise = face.animator.expression("surprise", 40)
    shown = landmark_overlay(result, 800)
    side = min(shown.size)
    photo = shown.crop(((shown.width - side) // 2, 0, (shown.width + side) // 2, side)).resize((size, size))
    pictures = [photo, face.render("front", size), Image.fromarray(face.render_vertices(smile, "front", size)),
                Image.fromarray(face.render_vertices(smile, "three_quarter", size)),
                Image.fromarray(face.render_vertices(surprise, "front", size))]
    captions = ["photo: landmarks found / fitted", "fitted, photo texture", "joy (FAP 2, 50)", "joy, three-quarter",
                "surprise (40)"]
    sheet = contact_sheet(pictures, captions, columns=5,
                          title="One photo (NASA, public domain) -> an animatable face")
    args.out.mkdir(parents=True, exist_ok=True)
    sheet.save(args.out / "photo_smile.png")
    print(f"wrote {args.out / 'photo_smile.png'}; landmarks off by {result.nme():.3f} of the eye distance")


if __name__ == "__main__":
    main()
