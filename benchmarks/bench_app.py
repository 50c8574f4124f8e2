"""The studio app in a real browser: slider change -> updated preview.

Run from the checkout (needs Debian's chromium and the playwright package,
both installed by the Quickstart's test command):

    .venv/bin/python benchmarks/bench_app.py [--moves 20] [--gallery gallery]

It serves the app, opens the Identikit page in headless Chromium and moves
sliders one keyboard step at a time (alternating sliders and directions).
For each move the browser's own clock times the key press until

- the new rendered preview picture is loaded on screen (target <= 300 ms),
- the 3D view has drawn the new mesh.

Figures are printed with the target and the ratio measured / target. The
browser and the server share the machine's two cores, so the figures include
the browser's own work; timings are noisy, compare within one run. With
``--gallery DIR`` it also saves screenshots of the pages there.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from browser_session import app_server, launch, move_slider, open_page  # noqa: E402
from report import print_table  # noqa: E402

TARGET_MS = 300.0
SLIDERS = ("Nose length", "Mouth width", "Face width", "Chin length", "Eye separation")


def full_page(page, path: Path, width: int = 1400) -> Path:
    """A screenshot of the whole page: Streamlit scrolls inside its main block, so the
    viewport is made as tall as the content first."""
    height = page.evaluate("() => document.querySelector('[data-testid=\"stMain\"]').scrollHeight")
    page.set_viewport_size({"width": width, "height": int(height)})
    page.wait_for_timeout(1000)
    bottom = page.evaluate("""() => Math.max(...[...document.querySelectorAll(
        '[data-testid="stMainBlockContainer"] [data-testid="stElementContainer"], [data-testid="stExpander"]')]
        .map((e) => e.getBoundingClientRect().bottom))""")
    page.set_viewport_size({"width": width, "height": int(bottom) + 48})
    page.wait_for_timeout(2500)
    page.screenshot(path=str(path), full_page=True)
    return path


def _press(page, slider: str, presses: int) -> None:
    """Move a slider right by keyboard (the caller waits for what it changes)."""
    thumb = page.get_by_role("slider", name=slider)
    thumb.focus()
    for _ in range(presses):
        thumb.press("ArrowRight")


def face_page_screenshots(context, url: str, out: Path) -> list[Path]:
    """Full-page screenshots of the Caricature (×2, top 5 proportions) and Expression (joy,
    one ARKit shape) pages, on the Random page's first face."""
    page = open_page(context, f"{url}/")
    page.locator('[data-testid="stSidebarNavLink"]', has_text="Caricature").click()
    page.locator('[data-testid="stImage"]', has_text="after: ×1.5,").wait_for(timeout=120_000)
    page.get_by_text("most distinctive proportions (top k)").click()
    page.locator('[data-testid="stImage"]', has_text="after: ×1.5, 5 proportion").wait_for(timeout=60_000)
    _press(page, "Factor", 10)
    page.locator('[data-testid="stImage"]', has_text="after: ×2, 5 proportion").wait_for(timeout=60_000)
    paths = [full_page(page, out / "app_caricature.png")]
    page.locator('[data-testid="stSidebarNavLink"]', has_text="Expression").click()
    page.locator('[data-testid="stImage"]', has_text="muscle-driven").wait_for(timeout=120_000)
    _press(page, "Joy", 14)
    page.locator('[data-testid="stImage"]', has_text="muscle-driven: joy 0.7").wait_for(timeout=60_000)
    page.get_by_text("ARKit blendshapes", exact=True).click()
    page.locator('[data-testid="stImage"]', has_text="ARKit: neutral").wait_for(timeout=120_000)
    page.get_by_role("tab", name="Mouth").click()
    _press(page, "mouthSmileLeft", 12)
    page.locator('[data-testid="stImage"]', has_text="ARKit: mouthSmileLeft 0.6").wait_for(timeout=60_000)
    paths.append(full_page(page, out / "app_expression.png"))
    page.close()
    return paths


def screenshots(context, url: str, out: Path) -> list[Path]:
    """Screenshots of the Random, Identikit (after some requests), Photo and Export pages,
    then of the Caricature and Expression pages."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    page = open_page(context, f"{url}/")
    page.wait_for_timeout(1500)
    paths.append(out / "app_random.png")
    page.screenshot(path=str(paths[-1]))
    page = open_page(context, f"{url}/identikit")
    move_slider(page, "Face length", presses=24)
    move_slider(page, "Mouth width", presses=20)
    page.wait_for_timeout(1500)
    paths.append(out / "app_identikit.png")
    page.screenshot(path=str(paths[-1]))
    # the Photo page, with scikit-image's public-domain NASA portrait (as gallery/photo_smile.png)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from photo_gallery import astronaut

    photo = astronaut()
    ph = context.new_page()
    ph.set_viewport_size({"width": 1300, "height": 1250})
    ph.goto(f"{url}/photo")
    ph.get_by_text("Upload a photo").wait_for(timeout=120_000)
    ph.locator('input[type="file"]').first.set_input_files(str(photo))
    ph.get_by_text("fitted landmarks off by").wait_for(timeout=180_000)
    ph.wait_for_timeout(3000)
    paths.append(out / "app_photo.png")
    ph.screenshot(path=str(paths[-1]))
    page.locator('[data-testid="stSidebarNavLink"]', has_text="Export").click()
    page.get_by_role("heading", name="Export").wait_for(timeout=60_000)
    page.get_by_role("button", name="GLB").wait_for(timeout=60_000)
    page.wait_for_timeout(2500)
    paths.append(out / "app_export.png")
    page.screenshot(path=str(paths[-1]))
    return paths + face_page_screenshots(context, url, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--moves", type=int, default=20, help="slider moves to time (default 20)")
    parser.add_argument("--gallery", type=Path, help="also save page screenshots into this folder")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    print(f"Face Studio app benchmark - {platform.node()}, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp, app_server(Path(tmp) / "server.log") as url, \
            sync_playwright() as p:
        browser = launch(p)
        context = browser.new_context(viewport={"width": 1500, "height": 1100})
        t = time.perf_counter()
        page = open_page(context, f"{url}/identikit")
        print(f"first page load (server start excluded): {time.perf_counter() - t:.1f} s")
        for label in SLIDERS[:2]:  # warm up: first renders, caches
            move_slider(page, label)
        preview, view = [], []
        for k in range(args.moves):
            label = SLIDERS[k % len(SLIDERS)]
            key = "ArrowRight" if (k // len(SLIDERS)) % 2 == 0 else "ArrowLeft"
            timing = move_slider(page, label, key=key, view=True)
            preview.append(timing["preview_ms"])
            view.append(timing["view_ms"])
            page.wait_for_timeout(300)  # a user's pause between moves
        rows = []
        for name, values in (("slider -> preview picture", preview), ("slider -> 3D view drawn", view)):
            med, p90 = np.median(values), np.percentile(values, 90)
            rows += [(f"{name} (median)", f"{med:.0f} ms", f"<= {TARGET_MS:.0f} ms", f"{med / TARGET_MS:.2f}"),
                     (f"{name} (p90)", f"{p90:.0f} ms", "-", "-")]
        print_table(rows)
        print(f"moves timed: {args.moves}; each one keyboard step of a slider (0.5 % of its range)")
        if args.gallery:
            for path in screenshots(context, url, args.gallery):
                print(f"wrote {path}")
        browser.close()


if __name__ == "__main__":
    main()
