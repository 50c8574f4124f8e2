"""The studio app under load: many browser sessions moving the Random page's σ slider.

Run from the checkout:

    .venv/bin/python benchmarks/bench_app_load.py [--sessions 10] [--changes 8] [--port 8600]

For each scenario (one session alone, then ``--sessions`` at once) it starts
a fresh app server, opens the sessions on the Random page (``/``) and, in
each, moves the σ slider ``--changes`` times. A change is timed from the
moment its new value is sent until that session has every picture of the new
run on hand: the crowd's contact sheet and the picked face's two preview
renders, each delivered in the page's messages *and* downloaded from the
server's media address, as a browser's ``<img>`` would. The time until the run
finished (the 3D view's mesh delivered too) is printed beside it.

The client
----------
The sessions are not Chromium tabs but a small client speaking Streamlit's own
protocol: a websocket to ``/_stcore/stream`` carrying the ``BackMsg`` and
``ForwardMsg`` protobufs from ``streamlit.proto``, exactly what the browser
sends for a slider change (a rerun with the slider's new widget state) and
receives (the page's deltas, the image addresses). Ten headless Chromium tabs
would each lay out the page, decode the pictures and draw the 3D view with
software WebGL (SwiftShader) on the same two cores as the server: the
figures would then measure the browsers as much as the server. The client's
own CPU time and the server's are printed, so the split can be checked.

σ values
--------
Every session starts at the page's default (σ = 2.0, seed 0, 9 faces) and
takes a seeded walk: each change moves the slider 1 to 3 steps (0.1 each) left
or right, as a user nudging it with the keyboard or a short drag does, with a
pause of 0.3 to 1 s between changes (looking at the new crowd). Sessions have
their own random streams, so they pick different values at different times
but, like real users starting from the same default, often meet the same
values. ``--sigmas uniform`` instead jumps to any of the slider's 26 values at
each change (a worst case for sharing work between sessions).

With ``--checkout DIR`` the server runs another copy of the project (e.g. the
last commit, for a before/after comparison in the same conditions); with
``--url`` it measures a server that is already running (e.g. several app
processes behind one address) instead of starting one.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import sys
import tempfile
import time
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))
from browser_session import free_port, serve as browser_serve  # noqa: E402
from report import print_table  # noqa: E402

TARGET_S = 3.0  #: median seconds per change with ``--sessions`` sessions
SIGMA_LABEL = "σ limit"  #: how the Random page's σ slider's label starts
SIGMA_RANGE = (0.5, 3.0)
SIGMA_STEP = 0.1
SIGMA_DEFAULT = 2.0
PICTURES = 3  #: the contact sheet and the two preview renders
PAUSE_S = (0.3, 1.0)  #: a user's look at the new crowd between changes
CHANGE_TIMEOUT_S = 300.0


# --- the app server ------------------------------------------------------------
@contextmanager
def serve(port: int, log: Path, checkout: Path | None = None):
    """Serve the app (this checkout's, or ``checkout``'s) on ``port``; yields (base URL, pid)."""
    from studio.app.launch import MAIN, app_command

    command = app_command(port)
    env = dict(os.environ, PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "egl"))
    if checkout is not None:
        command[command.index(str(MAIN))] = str(checkout / "studio" / "app" / "main.py")
        # first on the path: the checkout's ``studio`` package, not the installed one
        env["PYTHONPATH"] = os.pathsep.join([str(checkout), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    with browser_serve(command, port, log, env, str(checkout or ROOT)) as (url, proc):
        yield url, proc.pid


def cpu_seconds(pid: int | None) -> float:
    """User + system CPU time of a process (all its threads) so far, from /proc."""
    if pid is None:
        return float("nan")
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# --- one session, speaking Streamlit's protocol ------------------------------------
@dataclass
class Run:
    """What one script run of a session delivered, by the client's clock (seconds)."""

    sent: float
    pictures: list[str] = field(default_factory=list)  #: media addresses, in page order
    loaded: list[float] = field(default_factory=list)  #: when each picture was downloaded
    finished: float | None = None
    errors: list[str] = field(default_factory=list)
    fetches: list[asyncio.Task] = field(default_factory=list)


class Session:
    """A browser session of the app, without the browser: the page's protocol only."""

    def __init__(self, url: str):
        self.url = url
        self.ws = None
        self.slider_id: str | None = None
        self.page_hash = ""
        self.run: Run | None = None
        self._done = asyncio.Event()
        self._reader: asyncio.Task | None = None

    async def open(self) -> Run:
        """Connect and load the page (a first run without widget states)."""
        import websockets

        ws_url = self.url.replace("http", "ws", 1) + "/_stcore/stream"
        self.ws = await websockets.connect(ws_url, subprotocols=["streamlit"], max_size=None,
                                           open_timeout=60, ping_interval=None)
        self._reader = asyncio.create_task(self._read())
        return await self._rerun(None)

    async def set_sigma(self, sigma: float) -> Run:
        """Move the σ slider to ``sigma`` and wait until the run is over."""
        return await self._rerun(sigma)

    async def close(self) -> None:
        if self._reader is not None:
            self._reader.cancel()
        if self.ws is not None:
            await self.ws.close()

    async def _rerun(self, sigma: float | None) -> Run:
        from streamlit.proto.BackMsg_pb2 import BackMsg

        msg = BackMsg()
        state = msg.rerun_script
        state.query_string = ""
        state.page_script_hash = self.page_hash
        if sigma is not None:
            # the browser sends the widget states it holds; the others are at their defaults
            widget = state.widget_states.widgets.add()
            widget.id = self.slider_id
            widget.double_array_value.data.append(float(sigma))
        self._done.clear()
        self.run = Run(sent=time.perf_counter())
        await self.ws.send(msg.SerializeToString())
        await asyncio.wait_for(self._done.wait(), CHANGE_TIMEOUT_S)
        run = self.run
        await asyncio.gather(*run.fetches)
        return run

    async def _read(self) -> None:
        from streamlit.proto.ForwardMsg_pb2 import ForwardMsg

        async for data in self.ws:
            msg = ForwardMsg()
            msg.ParseFromString(data)
            kind = msg.WhichOneof("type")
            run = self.run
            if kind == "new_session":
                self.page_hash = msg.new_session.page_script_hash or self.page_hash
            elif kind == "navigation":
                self.page_hash = msg.navigation.page_script_hash or self.page_hash
            elif kind == "delta" and msg.delta.WhichOneof("type") == "new_element" and run is not None:
                element = msg.delta.new_element
                what = element.WhichOneof("type")
                if what == "slider" and element.slider.label.startswith(SIGMA_LABEL):
                    self.slider_id = element.slider.id
                elif what == "imgs":
                    for img in element.imgs.imgs:
                        run.pictures.append(img.url)
                        run.fetches.append(asyncio.create_task(self._fetch(run, img.url)))
                elif what == "exception":
                    run.errors.append(f"{element.exception.type}: {element.exception.message}")
            elif kind == "script_finished" and run is not None:
                status = ForwardMsg.ScriptFinishedStatus.Name(msg.script_finished)
                if status != "FINISHED_EARLY_FOR_RERUN":
                    run.finished = time.perf_counter()
                    self._done.set()

    async def _fetch(self, run: Run, address: str) -> None:
        """Download a picture as the page's <img> does; record when it is in."""
        url = address if address.startswith("http") else self.url + address

        def get() -> int:
            with urllib.request.urlopen(url, timeout=CHANGE_TIMEOUT_S) as r:
                return len(r.read())

        await asyncio.to_thread(get)
        run.loaded.append(time.perf_counter())


# --- scenarios -------------------------------------------------------------------
def sigma_walk(rng: np.random.Generator, changes: int, mode: str) -> list[float]:
    """The σ values a session moves to, from the default (each differs from the one before)."""
    lo, hi = (round(v / SIGMA_STEP) for v in SIGMA_RANGE)
    at, out = round(SIGMA_DEFAULT / SIGMA_STEP), []
    for _ in range(changes):
        if mode == "uniform":
            nxt = at
            while nxt == at:
                nxt = int(rng.integers(lo, hi + 1))
        else:
            step = int(rng.integers(1, 4)) * (1 if rng.random() < 0.5 else -1)
            nxt = at + step
            if not lo <= nxt <= hi:  # bounce off the slider's ends
                nxt = at - step
        at = nxt
        out.append(round(at * SIGMA_STEP, 1))
    return out


@dataclass
class Result:
    sessions: int
    picture_s: list[float]  #: per change: until every new picture was downloaded
    finished_s: list[float]  #: per change: until the run finished (3D view data delivered)
    load_s: list[float]  #: per session: the first page load
    server_cpu_s: float
    client_cpu_s: float
    wall_s: float
    pictures: dict[str, list[str]]  #: σ -> the run's picture addresses (content hashes)
    errors: list[str]


async def scenario(url: str, sessions: int, changes: int, mode: str, seed: int, pid: int | None) -> Result:
    """Open ``sessions`` sessions at once, then move σ ``changes`` times in each, concurrently."""
    clients = [Session(url) for _ in range(sessions)]
    loads = await asyncio.gather(*(c.open() for c in clients))
    if any(c.slider_id is None for c in clients):
        raise RuntimeError("the Random page has no σ slider (did the page fail? see the server log)")
    errors = [e for r in loads for e in r.errors]
    picture_s, finished_s, pictures = [], [], {}
    cpu0, client0, t0 = cpu_seconds(pid), time.process_time(), time.perf_counter()

    async def user(k: int, client: Session) -> None:
        rng = np.random.default_rng([seed, k])
        values = sigma_walk(rng, changes, mode)
        await asyncio.sleep(float(rng.uniform(0, 1)))  # sessions do not move in step
        for sigma in values:
            run = await client.set_sigma(sigma)
            errors.extend(run.errors)
            if len(run.loaded) < PICTURES:
                errors.append(f"σ={sigma}: {len(run.loaded)} pictures, expected {PICTURES}")
            else:
                picture_s.append(max(run.loaded) - run.sent)
                finished_s.append(run.finished - run.sent)
                pictures.setdefault(f"{sigma:.1f}", run.pictures)
            await asyncio.sleep(float(rng.uniform(*PAUSE_S)))

    await asyncio.gather(*(user(k, c) for k, c in enumerate(clients)))
    wall = time.perf_counter() - t0
    result = Result(sessions, picture_s, finished_s, [max(r.loaded, default=np.nan) - r.sent for r in loads],
                    cpu_seconds(pid) - cpu0, time.process_time() - client0, wall, pictures, errors)
    await asyncio.gather(*(c.close() for c in clients))
    return result


def rows_for(result: Result, target: bool) -> list[tuple[str, str, str, str]]:
    n = result.sessions
    who = "1 session" if n == 1 else f"{n} sessions"
    med, p90 = np.median(result.picture_s), np.percentile(result.picture_s, 90)
    fin_med, fin_p90 = np.median(result.finished_s), np.percentile(result.finished_s, 90)
    return [
        (f"{who}: σ change -> new pictures (median)", f"{med:.2f} s",
         f"<= {TARGET_S:g} s" if target else "-", f"{med / TARGET_S:.2f}" if target else "-"),
        (f"{who}: σ change -> new pictures (p90)", f"{p90:.2f} s", "-", "-"),
        (f"{who}: σ change -> run finished (median)", f"{fin_med:.2f} s", "-", "-"),
        (f"{who}: σ change -> run finished (p90)", f"{fin_p90:.2f} s", "-", "-"),
        (f"{who}: first page load (median)", f"{np.nanmedian(result.load_s):.1f} s", "-", "-"),
        (f"{who}: server CPU per change", f"{result.server_cpu_s / max(len(result.picture_s), 1):.2f} s", "-", "-"),
        (f"{who}: server CPU use (of {os.cpu_count()} cores)",
         f"{100 * result.server_cpu_s / result.wall_s:.0f} %", "-", "-"),
        (f"{who}: client CPU use", f"{100 * result.client_cpu_s / result.wall_s:.0f} %", "-", "-"),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sessions", type=int, default=10, help="concurrent sessions (default 10)")
    parser.add_argument("--changes", type=int, default=8, help="σ changes per session (default 8)")
    parser.add_argument("--port", type=int, help="port to serve the app on (default: a free one)")
    parser.add_argument("--sigmas", choices=("walk", "uniform"), default="walk",
                        help="walk: 1-3 slider steps a change (default); uniform: any value a change")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sessions' σ choices and pauses")
    parser.add_argument("--no-single", action="store_true", help="skip the one-session reference")
    parser.add_argument("--checkout", type=Path, help="serve the app of this copy of the project instead")
    parser.add_argument("--url", help="measure this running app (e.g. http://127.0.0.1:8501) instead of starting one")
    parser.add_argument("--pictures", type=Path, help="write σ -> picture addresses (content hashes) as JSON here")
    args = parser.parse_args()
    if args.sessions < 1 or args.changes < 1:
        parser.error("--sessions and --changes must be at least 1")

    print(f"Face Studio app load benchmark - {platform.node()}, Python {platform.python_version()}, "
          f"{os.cpu_count()} cores; load average before: {os.getloadavg()[0]:.1f}")
    counts = [args.sessions] if args.no_single or args.sessions == 1 else [1, args.sessions]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            if args.url:
                results.append(asyncio.run(scenario(args.url.rstrip("/"), n, args.changes, args.sigmas,
                                                    args.seed, None)))
                continue
            # a fresh server for each scenario: the crowds one computed must not warm the other's caches
            with serve(args.port or free_port(), Path(tmp) / f"server_{n}.log", args.checkout) as (url, pid):
                results.append(asyncio.run(scenario(url, n, args.changes, args.sigmas, args.seed, pid)))
            if results[-1].errors:
                print(f"errors with {n} session(s): {results[-1].errors[:5]}; server log:")
                print((Path(tmp) / f"server_{n}.log").read_text()[-3000:])
    rows = []
    for r in results:
        rows += rows_for(r, target=r.sessions == args.sessions and args.sessions > 1)
    print_table(rows)
    print(f"changes timed: {', '.join(f'{len(r.picture_s)} ({r.sessions} session(s))' for r in results)}; "
          f"σ choices: {args.sigmas}, seed {args.seed}; pause between changes {PAUSE_S[0]}-{PAUSE_S[1]} s; "
          f"load average after: {os.getloadavg()[0]:.1f}")
    if args.pictures:
        merged: dict[str, list[str]] = {}
        for r in results:
            for sigma, addresses in r.pictures.items():
                merged.setdefault(sigma, addresses)
        args.pictures.write_text(json.dumps(merged, indent=1, sort_keys=True))
        print(f"wrote {args.pictures}")
    if any(r.errors for r in results):
        sys.exit(1)


if __name__ == "__main__":
    main()
