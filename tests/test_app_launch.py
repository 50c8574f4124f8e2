"""``face-studio app``: the Streamlit server (and its render helper) never outlive the command."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request

import psutil
import pytest

from browser_session import free_port

STARTUP_SECONDS = 120


def _serve(port: int) -> subprocess.Popen:
    env = dict(os.environ, PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "egl"))
    proc = subprocess.Popen([sys.executable, "-m", "studio.cli", "app", "--port", str(port)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + STARTUP_SECONDS
    while True:
        assert proc.poll() is None, "the app command stopped"
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/_stcore/health", timeout=2) as r:
                if r.read().strip() == b"ok":
                    return proc
        except OSError:
            pass
        assert time.monotonic() < deadline, "the app did not start"
        time.sleep(0.3)


def _gone(pids, seconds: float = 30) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in pids):
            return True
        time.sleep(0.2)
    return False


def _port_free(port: int) -> bool:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/_stcore/health", timeout=2):
            return False
    except OSError:
        return True


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_the_server_stops_with_the_command(how):
    port = free_port()
    proc = _serve(port)
    server = psutil.Process(proc.pid).children()
    assert len(server) == 1, "the command serves through a Streamlit child process"
    # the server forked its render helper before Streamlit started: it is there before any page is asked for
    assert len(server[0].children()) == 1, "the server has no render helper process"
    children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    proc.send_signal(how)
    proc.wait(timeout=60)
    assert _gone(children), "the Streamlit server kept running after the command ended"
    assert _port_free(port)
