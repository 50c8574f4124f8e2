"""The app in a real browser, fed bad files: each upload gets one line of
error on its page, never a traceback or a server path, and the session's
other pages keep working (issue 15)."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from browser_session import browser_missing, open_page
from studio.formats.fdp_file import fdp_document

pytestmark = [pytest.mark.browser, pytest.mark.render, pytest.mark.slow]
browser_missing(skip_module=True)

ALERT = '[data-testid="stAlert"]'


@pytest.fixture
def page(browser, app_url):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1100})
    yield open_page(ctx, f"{app_url}/")  # the Random page: the session has a face
    ctx.close()


def _go(page, title: str):
    page.locator('[data-testid="stSidebarNavLink"]', has_text=title).click()
    page.get_by_role("heading", name=title).wait_for(timeout=60_000)


def _one_line_error(page, upload, path, words: str = ""):
    """Upload a file; wait for the page's error; it is one line, with no traceback or server path."""
    upload.set_input_files(str(path))
    alert = page.locator(ALERT).filter(has_text=words) if words else page.locator(ALERT)
    alert.first.wait_for(timeout=120_000)
    page.wait_for_timeout(500)  # the rerun that showed it has finished drawing
    texts = [t.strip() for t in page.locator(ALERT).all_inner_texts() if t.strip()]
    assert len(texts) == 1 and (not words or words in texts[0]), texts
    assert "\n" not in texts[0] and "Traceback" not in texts[0] and "/work/" not in texts[0], texts[0]
    body = page.locator("body").inner_text()
    assert "Traceback" not in body and 'File "' not in body


def _pages_work(page, titles):
    for title in titles:
        _go(page, title)
        page.wait_for_timeout(1500)  # let the page finish its run
        assert not page.locator(ALERT).count(), page.locator(ALERT).all_inner_texts()
        assert "Traceback" not in page.locator("body").inner_text()


def _bad_fdps(folder, studio):
    face = studio.random_faces(1, seed=2)[0]
    good = fdp_document(face.fdps)
    cases = {
        "no_sigma": ({"name": "random", "seed": 1, "index": 0}, "needs 'sigma'"),
        "source_5": ({"name": "caricature", "factor": 1.5, "mode": "difference", "source": 5},
                     "'source' of a caricature"),
        "surrogate": ({"name": "mine", "note": "\ud800"}, "lone surrogate"),
    }
    paths = []
    for name, (generator, words) in cases.items():
        doc = dict(good, generator=generator)
        paths.append((folder / f"{name}.fdp.json", json.dumps(doc), words))
    text = json.dumps(good)
    paths.append((folder / "huge.fdp.json", text.replace('"2.1": [', '"2.1": [' + "1" * 4001 + ", ", 1),
                  "out of range"))
    paths.append((folder / "twice.fdp.json", text.replace('"units": "mm",', '"units": "mm", "units": "mm",', 1),
                  "appears twice"))
    paths.append((folder / "deep.fdp.json", "[" * 100_000 + "]" * 100_000, "nested too deeply"))
    for path, content, _ in paths:
        path.write_text(content)
    return [(p, w) for p, _, w in paths]


def test_bad_fdp_uploads_on_the_export_page(page, tmp_path, studio):
    _go(page, "Export")
    upload = page.locator('input[type="file"]').first
    for path, words in _bad_fdps(tmp_path, studio):
        _one_line_error(page, upload, path, words)
    # the session's face is still the Random page's: every page that uses it works
    _pages_work(page, ("Caricature", "Expression", "Speech", "Export", "Random"))


def test_bad_photo_uploads_on_the_photo_page(page, tmp_path):
    _go(page, "Photo")
    strip = tmp_path / "strip.png"
    Image.new("L", (200_000, 32)).save(strip, optimize=True)  # 6 KB; aborted the detector before
    wide = tmp_path / "wide.png"
    Image.new("L", (40_000, 50)).save(wide, optimize=True)
    cut = tmp_path / "cut.jpg"
    Image.new("RGB", (640, 480), (120, 100, 90)).save(cut, quality=90)
    cut.write_bytes(cut.read_bytes()[:600])
    fake = tmp_path / "fake.png"
    fake.write_bytes(b"not a picture at all")
    upload = page.locator('input[type="file"]').first
    for path, words in ((strip, "200000x32"), (wide, "40000x50"), (cut, "truncated"), (fake, "not an image")):
        _one_line_error(page, upload, path, words)
    good = tmp_path / "plain.png"
    Image.new("RGB", (640, 480), (200, 190, 180)).save(good)
    marks = page.locator('input[type="file"]').nth(1)
    ljson = tmp_path / "bad.ljson"
    ljson.write_text('{"version": 2, "groups": {"a": {"landmarks": 5}}}')
    upload.set_input_files(str(good))
    _one_line_error(page, marks, ljson, "'points' must be a list")
    _pages_work(page, ("Random", "Caricature", "Export"))
