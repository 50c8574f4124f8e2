"""Start the studio app: ``streamlit run studio/app/main.py`` with settings for
a local, offline studio."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ..errors import StudioError

MAIN = Path(__file__).with_name("main.py")


def app_command(port: int = 8501, host: str = "127.0.0.1", browser: bool = False) -> list[str]:
    """The command line that serves the app.

    Parameters
    ----------
    port : int
        TCP port, 1024..65535.
    host : str
        Address to listen on; ``0.0.0.0`` to share on the network.
    browser : bool
        Open a browser tab once the server runs.
    """
    if not isinstance(port, int) or not 1024 <= port <= 65535:
        raise StudioError(f"port must be a whole number from 1024 to 65535, not {port!r}")
    return [sys.executable, "-m", "streamlit", "run", str(MAIN),
            "--server.port", str(port), "--server.address", host,
            "--server.headless", "false" if browser else "true",
            "--browser.gatherUsageStats", "false",
            "--server.fileWatcherType", "none",
            "--client.toolbarMode", "minimal",
            "--server.maxUploadSize", "40",  # MB: camera photos (FDP and landmark files are checked smaller)
            "--global.developmentMode", "false"]


def run_app(port: int = 8501, host: str = "127.0.0.1", browser: bool = False) -> int:
    """Serve the app until interrupted; returns Streamlit's exit code."""
    env = dict(os.environ)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    return subprocess.call(app_command(port, host, browser), env=env)
