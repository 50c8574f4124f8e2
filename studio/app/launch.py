"""Start the studio app: Streamlit serving studio/app/main.py (through
:mod:`.serve`, which starts the render helper first) with settings for a
local, offline studio."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from ..base.errors import StudioError

MAIN = Path(__file__).with_name("main.py")
#: The script argument that has the served app draw in a helper process
#: (:mod:`studio.render.helper`; a test's in-process app draws on its GL thread).
RENDER_HELPER = "--render-helper"
#: How long the server may take to stop after SIGTERM before it is killed.
STOP_TIMEOUT_S = 10.0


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
    # this checkout's studio (not whichever the working folder holds), by path
    serve = (f"import sys; sys.path.insert(0, {str(MAIN.parents[2])!r}); "
             "from studio.app.serve import main; sys.exit(main())")
    return [sys.executable, "-c", serve,
            "--server.port", str(port), "--server.address", host,
            "--server.headless", "false" if browser else "true",
            "--browser.gatherUsageStats", "false",
            "--server.fileWatcherType", "none",
            "--client.toolbarMode", "minimal",
            "--server.maxUploadSize", "40",  # MB: camera photos (FDP and landmark files are checked smaller)
            "--global.developmentMode", "false"]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the server gets SIGTERM when the process that started it dies,
    however it dies (even SIGKILL, which no handler sees)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_app(port: int = 8501, host: str = "127.0.0.1", browser: bool = False) -> int:
    """Serve the app until interrupted or terminated; returns Streamlit's exit code.

    SIGTERM, SIGINT and SIGHUP are passed on to the Streamlit server, which
    is waited for: it never outlives this process (it would keep serving the
    port, reparented to PID 1).
    """
    env = dict(os.environ)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    child = subprocess.Popen(app_command(port, host, browser), env=env,
                             preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def forward(signum, _frame):
        if child.poll() is None:
            child.send_signal(signal.SIGTERM if signum == signal.SIGHUP else signum)

    previous = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    try:
        while True:
            try:
                return child.wait()
            except KeyboardInterrupt:  # the handler forwarded it; wait for the server to stop
                continue
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
