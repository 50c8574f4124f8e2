"""Make ``studio/app/icon.png``: the app's page icon (favicon), the generic face
rendered by the studio itself and shipped, so the app needs no network for it
(Streamlit fetches a ``:material/...:`` page icon from fonts.gstatic.com).

    .venv/bin/python scripts/app_icon.py
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from studio.formats.png import save_png
from studio.generic.mesh import load_generic_mesh
from studio.render.renderer import render_face

ROOT = Path(__file__).resolve().parents[1]
#: Side of the icon file, pixels (browsers scale it to 16-32).
ICON_SIZE = 64


def main() -> None:
    picture = Image.fromarray(render_face(load_generic_mesh().vertices, "three_quarter", 512).color)
    # the head's square: the frame shows the neck and shoulders below it
    head = picture.crop((70, 45, 460, 435)).resize((ICON_SIZE, ICON_SIZE), Image.LANCZOS)
    out = ROOT / "studio" / "app" / "icon.png"
    save_png(head, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
