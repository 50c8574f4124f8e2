"""Drive the studio app in a real headless Chromium (Playwright): shared by
``tests/test_app_browser.py`` and ``benchmarks/bench_app.py``.

Chromium is Debian's (``/usr/bin/chromium``); Playwright only drives it (it
never downloads a browser of its own).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

from studio.app.launch import app_command

#: flags for a closed network and no GPU (software WebGL through SwiftShader)
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader"]
#: the front rendered picture of the face preview
PREVIEW_IMAGE = '[data-testid="stImage"] img'
STARTUP_SECONDS = 120


def chromium() -> str | None:
    """Path of the Chromium executable, or None."""
    return os.environ.get("FACE_STUDIO_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def browser_missing(skip_module: bool = False) -> str | None:
    """Why the browser tests cannot run here (None: they can). With
    ``skip_module``, skip the calling test module instead, unless
    ``FACE_STUDIO_REQUIRE_BROWSER=1`` (CI), where that is an error."""
    try:
        import playwright.sync_api  # noqa: F401
        reason = None if chromium() else "Chromium is not installed (Debian: apt-get install chromium)"
    except ImportError:
        reason = "the playwright package is not installed"
    if reason and skip_module:
        import pytest

        if os.environ.get("FACE_STUDIO_REQUIRE_BROWSER") == "1":
            raise RuntimeError(f"browser tests required, but {reason}")
        pytest.skip(reason, allow_module_level=True)
    return reason


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def serve(command: list[str], port: int, log: Path, env: dict | None = None, cwd: str | None = None):
    """Run an app server command on ``port`` until it answers its health check;
    yields (base URL, process); stops it afterwards."""
    env = dict(os.environ if env is None else env)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    with open(log, "w") as out:
        proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=cwd)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + STARTUP_SECONDS
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the app server stopped (code {proc.returncode}); see {log}")
            try:
                with urllib.request.urlopen(f"{url}/_stcore/health", timeout=2) as r:
                    if r.read().strip() == b"ok":
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the app server did not answer within {STARTUP_SECONDS} s; see {log}")
            time.sleep(0.3)
        yield url, proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


@contextmanager
def app_server(log: Path):
    """Serve the app on a free port for the duration; yields its base URL."""
    port = free_port()
    with serve(app_command(port), port, log) as (url, _):
        yield url


def launch(playwright):
    return playwright.chromium.launch(executable_path=chromium(), args=CHROMIUM_FLAGS)


# Records, in the page, when the preview picture's address last changed and
# the new picture finished loading (epoch milliseconds, as the 3D view's).
_WATCH_PREVIEW = """
() => {
  if (window.__preview) return;
  window.__preview = { src: null, at: 0, changes: 0 };
  const check = () => {
    const img = document.querySelector('%s');
    if (!img || img.src === window.__preview.src) return;
    const src = img.src;
    const done = () => {
      if (img.src !== src) return;
      window.__preview.src = src; window.__preview.changes += 1;
      window.__preview.at = performance.timeOrigin + performance.now();
    };
    if (img.complete && img.naturalWidth) done(); else img.addEventListener('load', done, { once: true });
  };
  new MutationObserver(check).observe(document.body, { subtree: true, childList: true, attributes: true,
                                                      attributeFilter: ['src'] });
  check();
}
""" % PREVIEW_IMAGE


def open_page(context, url: str):
    """A new tab at ``url`` with the preview picture loaded and watched."""
    page = context.new_page()
    page.goto(url)
    page.wait_for_selector(PREVIEW_IMAGE, timeout=STARTUP_SECONDS * 1000)
    page.evaluate(_WATCH_PREVIEW)
    page.wait_for_function("() => window.__preview.changes >= 1", timeout=60_000)
    return page


def viewer_state(page) -> dict:
    """The 3D view's counters (``window.faceViewer`` in its frame), once it has drawn a mesh."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for frame in page.frames:
            if "face_viewer" in frame.url:
                state = frame.evaluate("() => window.faceViewer || null")
                if state and state["updates"] >= 1:
                    return state
        page.wait_for_timeout(200)
    raise RuntimeError("the page has no 3D view frame")


def move_slider(page, label: str, key: str = "ArrowRight", presses: int = 1, view: bool = False) -> dict:
    """Move a slider by keyboard and wait for the new preview picture.

    Returns
    -------
    dict
        ``preview_ms``: milliseconds from the key press until the new picture
        was on screen, by the browser's clock; with ``view``, also
        ``view_ms``: until the 3D view had drawn the new mesh.
    """
    thumb = page.get_by_role("slider", name=label)
    thumb.focus()
    before = page.evaluate("() => window.__preview.changes")
    revision = viewer_state(page)["revision"] if view else None
    start = page.evaluate("() => performance.timeOrigin + performance.now()")
    for _ in range(presses):
        thumb.press(key)
    page.wait_for_function(f"() => window.__preview.changes > {before}", timeout=60_000)
    out = {"preview_ms": page.evaluate("() => window.__preview.at") - start}
    if view:
        deadline = time.monotonic() + 60
        while (state := viewer_state(page))["revision"] == revision and time.monotonic() < deadline:
            page.wait_for_timeout(20)
        out["view_ms"] = state["drawnAt"] - start
    return out
