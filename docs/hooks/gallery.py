"""MkDocs hook: the checkout's gallery/ becomes the site's gallery/.

The pictures stay in one place (gallery/, which `face-studio gallery`
rewrites); a page links them as if they were docs/gallery/NAME, e.g.
``![](../gallery/caricatures.png)`` from docs/methods/, and
`mkdocs build --strict` checks those links like any other.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

GALLERY = Path(__file__).resolve().parents[2] / "gallery"


def on_files(files, config):
    for path in sorted(GALLERY.iterdir()):
        if path.is_file() and not path.name.startswith("."):
            files.append(File.generated(config, f"gallery/{path.name}", abs_src_path=str(path)))
    return files
