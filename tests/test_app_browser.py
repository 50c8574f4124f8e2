"""End to end: the studio app in a real headless Chromium (Debian's, driven by
Playwright): sliders, the preview, the 3D view, page switches, downloads,
two browser sessions at once.

Needs ``/usr/bin/chromium`` and the ``playwright`` package (``.ci/run``
installs both). Without them the tests skip, unless
``FACE_STUDIO_REQUIRE_BROWSER=1`` (set by CI), where they fail instead.
"""

from __future__ import annotations

import io
import json
import re
import time

import numpy as np
import pytest
import trimesh

from browser_session import browser_missing, move_slider, open_page, viewer_state

pytestmark = [pytest.mark.browser, pytest.mark.render, pytest.mark.slow]


browser_missing(skip_module=True)

def exported_vertices(mesh) -> int:
    """The generic vertices on the triangles a GLB carries (the layers it leaves out aside)."""
    from studio.formats.glb import left_out

    keep = [k for k, name in enumerate(mesh.materials) if name not in left_out(mesh)]
    return len(np.unique(mesh.triangles[np.isin(mesh.triangle_material, keep)]))



@pytest.fixture
def context(browser):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1100}, accept_downloads=True)
    yield ctx
    ctx.close()


def _front_src(page) -> str:
    return page.evaluate("() => window.__preview.src")


def test_the_app_asks_nothing_of_other_hosts(context, app_url):
    """Offline use: every request of the first page (its icon included) goes to the app's own server."""
    hosts = set()
    context.on("request", lambda request: hosts.add(request.url.split("/")[2] if "://" in request.url else ""))
    page = open_page(context, app_url)
    page.wait_for_timeout(1500)  # the favicon and late assets
    icon = page.evaluate("() => [...document.querySelectorAll('link[rel~=icon]')].map(l => l.href)")
    assert icon and all(href.startswith(app_url) or href.startswith("data:") for href in icon), icon
    assert hosts <= {app_url.split("/")[2], ""}, hosts


def test_moving_a_slider_changes_the_preview_and_the_3d_view(context, app_url, tmp_path):
    page = open_page(context, f"{app_url}/identikit")
    before_src, before_view = _front_src(page), viewer_state(page)
    assert before_view["vertices"] > 20000 and before_view["updates"] >= 1
    thumb = page.get_by_role("slider", name="Nose length")
    start_value = float(thumb.input_value())
    timing = move_slider(page, "Nose length", presses=6, view=True)
    assert _front_src(page) != before_src
    assert float(thumb.input_value()) > start_value
    page.get_by_text("set by you").first.wait_for(timeout=30_000)
    page.wait_for_timeout(1000)  # all reruns of the quick presses done
    captions = page.locator('[data-testid="stCaptionContainer"]', has_text="set by you")
    assert captions.count() == 1  # only the moved slider is a request
    assert viewer_state(page)["revision"] > before_view["revision"]
    # the timings are benchmark figures (benchmarks/bench_app.py), not pass marks
    print(f"slider -> preview {timing['preview_ms']:.0f} ms, -> 3D view {timing['view_ms']:.0f} ms")
    page.screenshot(path=str(tmp_path / "identikit.png"))


def test_page_switch_and_glb_download(context, app_url, tmp_path, studio):
    page = open_page(context, f"{app_url}/identikit")
    page.locator('[data-testid="stSidebarNavLink"]', has_text="Export").click()
    page.get_by_role("heading", name="Export").wait_for(timeout=60_000)
    with page.expect_download(timeout=120_000) as info:
        page.get_by_role("button", name="GLB").click()
    path = tmp_path / "face.glb"
    info.value.save_as(path)
    assert info.value.suggested_filename.endswith(".glb")
    scene = trimesh.load(io.BytesIO(path.read_bytes()), file_type="glb", force="scene")
    assert sum(len(g.vertices) for g in scene.geometry.values()) >= exported_vertices(studio.mesh)
    page.locator('[data-testid="stSidebarNavLink"]', has_text="Random").click()
    page.get_by_role("heading", name="Random faces").wait_for(timeout=60_000)
    page.wait_for_selector('[data-testid="stImage"] img', timeout=120_000)


def test_two_browser_sessions_render_side_by_side(browser, app_url):
    # Streamlit runs each session in its own thread; the renderer's one GL
    # worker thread must serve both (see ../shared/FACTS.md).
    contexts = [browser.new_context(viewport={"width": 1300, "height": 1000}) for _ in range(2)]
    try:
        pages = [open_page(c, f"{app_url}/identikit") for c in contexts]
        for page, label in zip(pages, ("Mouth width", "Face length")):
            before = _front_src(page)
            move_slider(page, label, presses=3)
            assert _front_src(page) != before
        assert all(viewer_state(p)["updates"] >= 1 for p in pages)
        assert not pages[0].get_by_text("Traceback").count()
    finally:
        for c in contexts:
            c.close()


def test_photo_page_upload_gives_a_textured_face(context, app_url, tmp_path, studio):
    from PIL import Image

    face = studio.random_faces(1, seed=12, sigma=2.0)[0]
    r = studio.renderer.render(face.vertices, "front", 600)
    photo = tmp_path / "portrait.jpg"
    Image.fromarray(r.color).save(photo, quality=92)
    page = context.new_page()
    page.goto(f"{app_url}/photo")
    page.get_by_text("Upload a photo").wait_for(timeout=120_000)
    page.locator('input[type="file"]').first.set_input_files(str(photo))
    page.get_by_text("fitted landmarks off by").wait_for(timeout=180_000)
    page.wait_for_selector('[data-testid="stImage"] img', timeout=60_000)
    assert viewer_state(page)["vertices"] > 20000
    with page.expect_download(timeout=60_000) as info:
        page.get_by_role("button", name="Landmarks (.pts)").click()
    path = tmp_path / "found.pts"
    info.value.save_as(path)
    from studio.formats.landmark_file import read_landmarks

    assert read_landmarks(path).shape == (68, 2)


def _editor_frame(page):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for frame in page.frames:
            if "landmark_editor" in frame.url and frame.evaluate("() => (window.landmarkEditor || {}).renders || 0"):
                return frame
        page.wait_for_timeout(200)
    raise RuntimeError("the page has no landmark editor frame")


def test_photo_page_landmarks_are_dragged_and_refitted(context, app_url, tmp_path, studio):
    from PIL import Image

    from studio.formats.landmark_file import read_landmarks

    face = studio.random_faces(1, seed=13, sigma=2.0)[0]
    r = studio.renderer.render(face.vertices, "front", 600)
    photo = tmp_path / "portrait.png"
    Image.fromarray(r.color).save(photo)
    page = context.new_page()
    page.goto(f"{app_url}/photo")
    page.get_by_text("Upload a photo").wait_for(timeout=120_000)
    page.locator('input[type="file"]').first.set_input_files(str(photo))
    page.get_by_text("fitted landmarks off by").wait_for(timeout=180_000)
    editor = _editor_frame(page)
    before = editor.evaluate("() => window.landmarkEditor.points.map((p) => p.slice())")
    # drag the chin (landmark 8) down with the mouse
    box = editor.locator('circle.mark[data-index="8"]').bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y + 12, steps=4)
    page.mouse.up()
    # and the right mouth corner (48) with the keyboard: three big steps left
    editor.locator('circle.mark[data-index="48"]').focus()
    for _ in range(3):
        editor.locator('circle.mark[data-index="48"]').press("Shift+ArrowLeft")
    assert editor.evaluate("() => window.landmarkEditor.moved") == 2
    moved = editor.evaluate("() => window.landmarkEditor.points.map((p) => p.slice())")
    assert moved[8][1] > before[8][1] + 3 and moved[48][0] < before[48][0] - 3
    editor.get_by_role("button", name="Fit these landmarks").click()
    page.get_by_text("dragged in the app").wait_for(timeout=120_000)
    with page.expect_download(timeout=60_000) as info:
        page.get_by_role("button", name="Landmarks (.pts)").click()
    path = tmp_path / "edited.pts"
    info.value.save_as(path)
    got = read_landmarks(path)
    assert abs(got[8, 1] - moved[8][1]) < 0.05 and abs(got[48, 0] - moved[48][0]) < 0.05
    # back to the detector's landmarks
    page.get_by_role("button", name="Back to the found landmarks").click()
    page.get_by_text("dragged in the app").wait_for(state="detached", timeout=120_000)
    assert not page.get_by_text("Traceback").count()


def _picture_src(page, caption: str) -> str:
    """The address of the rendered picture whose caption starts with ``caption``."""
    return page.locator('[data-testid="stImage"]', has_text=re.compile("^" + re.escape(caption))).locator(
        "img").get_attribute("src")


def _to_page(context, app_url: str, title: str):
    """A session with a face (the Random page makes one), switched to the page ``title``."""
    page = open_page(context, f"{app_url}/")
    page.locator('[data-testid="stSidebarNavLink"]', has_text=title).click()
    page.get_by_role("heading", name=title).wait_for(timeout=60_000)
    return page


def _press(page, slider: str, presses: int) -> None:
    thumb = page.get_by_role("slider", name=slider)
    thumb.focus()
    for _ in range(presses):
        thumb.press("ArrowRight")


def test_caricature_page_factor_changes_the_caricature(context, app_url):
    page = _to_page(context, app_url, "Caricature")
    page.locator('[data-testid="stImage"]', has_text="after: ×1.5,").wait_for(timeout=120_000)
    before, after = _picture_src(page, "before:"), _picture_src(page, "after:")
    assert before != after
    _press(page, "Factor", 4)  # 1.5 -> 1.7
    page.locator('[data-testid="stImage"]', has_text="after: ×1.7,").wait_for(timeout=60_000)
    assert _picture_src(page, "after:") not in (after, before)
    assert _picture_src(page, "before:") == before
    assert page.locator('[data-testid="stMetric"]', has_text="Distinctiveness").inner_text().count("→") == 1
    page.get_by_role("button", name="Make the caricature the current face").click()
    page.get_by_text("The caricature is now the current face").wait_for(timeout=60_000)
    page.locator('[data-testid="stSidebar"]').get_by_text("caricature ×1.7").wait_for(timeout=60_000)
    assert not page.get_by_text("Traceback").count()


def test_expression_page_sliders_change_the_pictures(context, app_url, tmp_path):
    page = _to_page(context, app_url, "Expression")
    page.locator('[data-testid="stImage"]', has_text="muscle-driven").wait_for(timeout=120_000)
    neutral = _picture_src(page, "neutral")
    disp, musc = _picture_src(page, "ICT scans transferred"), _picture_src(page, "muscle-driven")
    _press(page, "Joy", 10)  # 0 -> 0.5
    page.locator('[data-testid="stImage"]', has_text="muscle-driven: joy 0.5").wait_for(timeout=60_000)
    page.locator('[data-testid="stImage"]', has_text="(displacement): joy 0.5").wait_for(timeout=60_000)
    disp1, musc1 = _picture_src(page, "ICT scans transferred"), _picture_src(page, "muscle-driven")
    assert disp1 != disp and musc1 != musc and disp1 != musc1
    assert _picture_src(page, "neutral") == neutral
    # the ARKit expander: built when opened; a slider moves its picture
    page.get_by_text("ARKit blendshapes", exact=True).click()
    page.locator('[data-testid="stImage"]', has_text="ARKit: neutral").wait_for(timeout=120_000)
    rest = _picture_src(page, "ARKit:")
    page.get_by_role("tab", name="Jaw").click()
    _press(page, "jawOpen", 10)
    page.locator('[data-testid="stImage"]', has_text="ARKit: jawOpen 0.5").wait_for(timeout=60_000)
    assert _picture_src(page, "ARKit:") != rest
    # the blendshape GLB, built on click
    with page.expect_download(timeout=120_000) as info:
        page.get_by_role("button", name="Blendshapes: 52 ARKit + 14 visemes (GLB)").click()
    path = tmp_path / "blendshapes.glb"
    info.value.save_as(path)
    data = path.read_bytes()
    doc = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    names = doc["meshes"][0]["extras"]["targetNames"]
    assert len(names) == 66 and names[:2] == ["browDownLeft", "browDownRight"] and "jawOpen" in names
    assert not page.get_by_text("Traceback").count()


def test_speech_page_plays_a_clip_with_sound(context, app_url, tmp_path):
    """Speak: a progress bar, then a playable MP4 with a video and an audio stream."""
    from test_speech import HAVE_ESPEAK

    if not HAVE_ESPEAK:
        pytest.skip("libespeak-ng1 is not installed")
    page = _to_page(context, app_url, "Speech")
    page.get_by_role("button", name="Speak").wait_for(timeout=60_000)
    page.get_by_label("Text").fill("Papa bought a map.")
    page.get_by_role("button", name="Speak").click()
    page.locator("video").wait_for(timeout=180_000)
    # the browser decodes it: a duration as long as the speech
    duration = page.wait_for_function(
        "() => { const v = document.querySelector('video'); return v && v.readyState >= 1 && v.duration; }",
        timeout=60_000).json_value()
    assert 0.8 < duration < 3.0
    with page.expect_download(timeout=60_000) as info:
        page.get_by_role("button", name="Video (MP4, H.264 + AAC)").click()
    path = tmp_path / "speech.mp4"
    info.value.save_as(path)
    data = path.read_bytes()
    assert data[4:8] == b"ftyp" and b"mp4a" in data and b"avc1" in data
    assert not page.get_by_text("Traceback").count()
