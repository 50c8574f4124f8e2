"""Shared fixtures: one Studio (its data and engines are built once per run)
and a seeded random generator."""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np
import pytest

from studio.studio import Studio

# The built models (studio/base/cache.py) go to a folder of this test session, made
# once and shared by its subprocesses: the suite neither reads nor fills the user's
# cache (a developer's FACE_STUDIO_CACHE is used as it is).
_SESSION_CACHE = None
if "FACE_STUDIO_CACHE" not in os.environ:
    _SESSION_CACHE = os.environ["FACE_STUDIO_CACHE"] = tempfile.mkdtemp(prefix="face-studio-test-cache-")


def pytest_sessionfinish(session, exitstatus):
    if _SESSION_CACHE is not None:
        shutil.rmtree(_SESSION_CACHE, ignore_errors=True)


@pytest.fixture
def rng():
    """A seeded generator: tests are repeatable."""
    return np.random.default_rng(20261214)


@pytest.fixture(scope="session")
def studio() -> Studio:
    return Studio()


@pytest.fixture(scope="session")
def mesh(studio):
    return studio.mesh


@pytest.fixture(scope="session")
def fdps(studio):
    return studio.feature_points


@pytest.fixture(scope="session")
def generic_points(mesh, fdps):
    return fdps.positions(mesh.vertices)


@pytest.fixture(scope="session")
def calibrator(studio):
    return studio.calibrator


@pytest.fixture(scope="session")
def model(studio):
    return studio.model


@pytest.fixture(scope="session")
def database(studio):
    return studio.database


@pytest.fixture(scope="session")
def random_sets(studio):
    """100 random FDP sets at k = 3 (the acceptance population)."""
    return np.stack([f.fdps for f in studio.random_faces(100, seed=11, sigma=3.0)])


# --- the app in a real browser (tests/test_app_browser.py, tests/test_app_bad_uploads.py) ---
@pytest.fixture(scope="module")
def app_url(tmp_path_factory):
    """The app served on a free port for a test module; its base URL."""
    from browser_session import app_server

    with app_server(tmp_path_factory.mktemp("app") / "server.log") as url:
        yield url


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium, driven by Playwright, for a test module."""
    from playwright.sync_api import sync_playwright

    from browser_session import launch

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()
