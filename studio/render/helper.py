"""Pictures drawn by a helper process, on the machine's other core.

A command's first picture waits for PyOpenGL's import and a GL context (about
half a second), and the calibration, the exports and the drawing all hold
Python's one interpreter lock: on a thread they take turns. A helper process
makes the context while the command imports and loads its models, then draws
(stills and clip frames) while the command works on; the command sends it
plain arrays (:mod:`.gl`) and gets pixels back.

A front end turns it on (:func:`allow_helper`): the CLI for its one command
(a fork, started as the command starts, :func:`start_helper`, or at the
renderer's first warm-up or render if this process has no GL context yet),
the app's server for all its sessions (forked before Streamlit starts its
threads, :mod:`studio.app.serve`; a server started otherwise spawns a new
interpreter, as forking a threaded process is not safe). Crowd workers,
in-process test harnesses and library callers keep the GL thread. The helper
runs the same :class:`.gl.Server` as the GL thread, so the pictures are the
same bytes. It ends with its front end's process (its end of the pipe
closes; the front end also terminates it at exit), and a fork never runs
anything of the command's: it leaves with ``os._exit``. If it dies, the next
call raises a one-line :class:`~studio.base.errors.StudioError` and this
process draws from then on.
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
from collections import deque
from concurrent.futures import Future
from pathlib import Path

from ..base.errors import StudioError

log = logging.getLogger(__name__)

_allowed = False
_spawn = False
_owner = 0  #: the process that allowed it
_helper: "RenderHelper | None" = None
_lock = threading.Lock()


def allow_helper(allowed: bool = True, spawn: bool = False) -> None:
    """Let renders go to a helper process (a front end's
    choice: see the module's notes). For this process only: a process forked
    from it (a multiprocessing worker) draws itself.

    ``spawn``: start the helper as a new interpreter rather than a fork of this
    process (for a server with threads of its own, the app: forking a
    threaded process is not safe).
    """
    global _allowed, _owner, _spawn
    _allowed, _owner, _spawn = bool(allowed), os.getpid(), bool(spawn)


def _mine() -> bool:
    return _allowed and _owner == os.getpid()


def start_helper(size: int, antialias: bool = True) -> None:
    """Start the helper now, if allowed (a front end that knows its command will
    draw ``size`` pictures: the helper imports while this process does)."""
    global _helper
    with _lock:
        if _mine() and _helper is None and isinstance(size, int) and 16 <= size <= 4096:
            try:
                _helper = RenderHelper(size, 4 if antialias else 0, _spawn)
            except OSError as exc:
                log.info("no render helper process (%s): rendering on a thread", exc)


def helper(size: int, samples: int, has_context: bool) -> "RenderHelper | None":
    """The running helper, started (preparing a ``size``² framebuffer of ``samples``)
    if allowed, not yet started and this process ``has_context`` no GL context of its own; None
    where renders stay on this process's GL thread."""
    global _helper
    if not _mine():
        return None
    with _lock:
        if _helper is not None and not _helper.alive:
            _helper = None  # it stopped (its failure was reported): this process draws from now on
            allow_helper(False)
            return None
        # a fork only from a process of one thread (another thread may hold a lock the
        # child would need); a threaded command draws on its GL thread instead
        if _helper is None and not has_context and (_spawn or threading.active_count() == 1):
            try:
                _helper = RenderHelper(size, samples, _spawn)
            except OSError as exc:  # no fork (resource limits): the GL thread draws
                log.info("no render helper process (%s): rendering on a thread", exc)
                allow_helper(False)
        return _helper


class RenderHelper:
    """A forked or spawned process that renders for this one (see the module's notes).

    Calls are answered in order; a reader thread takes the answers, so
    several may be under way (a clip's next frame is asked for while the last
    is drawn) without either process blocking on a full pipe.
    """

    def __init__(self, size: int, samples: int, spawn: bool = False):
        import multiprocessing.connection as mpc

        self._process = None
        if spawn:
            here, there = socket.socketpair()
            package_root = str(Path(__file__).resolve().parents[2])  # the folder holding ``studio``
            code = (f"import sys; sys.path.insert(0, {package_root!r}); from studio.render.helper import "
                    f"_serve_spawned; _serve_spawned({there.fileno()}, {int(size)}, {int(samples)})")
            try:
                # its own session: a terminal's Ctrl+C is the server's; the server's exit (the
                # socket's end) ends it
                self._process = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL,
                                                 pass_fds=(there.fileno(),), start_new_session=True)
            finally:
                there.close()
            pid, ours = self._process.pid, mpc.Connection(here.detach())
        else:
            ours, theirs = mpc.Pipe(duplex=True)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:  # the helper: never returns into the command's code
                code = 1
                try:
                    ours.close()
                    code = _serve(theirs, size, samples)
                finally:
                    os._exit(code)
            theirs.close()
        log.info("pictures are drawn by a helper process (pid %d)", pid)
        self.pid, self._conn, self.alive = pid, ours, True
        self._lock = threading.Lock()
        self._waiting: deque[Future] = deque()
        self._stopped: str | None = None
        threading.Thread(target=self._read, name="face-studio-render-helper", daemon=True).start()
        atexit.register(self.stop)

    def submit(self, method: str, *args) -> Future:
        """Ask the helper for ``method(*args)`` (see :func:`_serve`); its future result."""
        future: Future = Future()
        with self._lock:
            if self._stopped is not None:
                raise StudioError(self._stopped)
            self._waiting.append(future)
            try:
                self._conn.send((method, args))
            except (OSError, ValueError):  # the pipe is gone: the reader says why
                pass
        return future

    def call(self, method: str, *args):
        """:meth:`submit`, waited for."""
        return self.submit(method, *args).result()

    def _read(self) -> None:
        while True:
            try:
                kind, value = self._conn.recv()
            except (EOFError, OSError):
                break
            future = self._waiting.popleft()
            if kind == "error":
                future.set_exception(value)
            else:
                future.set_result(value)
        with self._lock:
            self.alive = False
            self._stopped = f"the render helper process stopped ({self._exit_status()})"
            while self._waiting:
                self._waiting.popleft().set_exception(StudioError(self._stopped))

    def _exit_status(self) -> str:
        try:
            _, status = os.waitpid(self.pid, 0)
        except ChildProcessError:
            return "exit status unknown"
        if os.WIFSIGNALED(status):
            return f"killed by signal {os.WTERMSIG(status)}"
        return f"exit code {os.WEXITSTATUS(status)}"

    def stop(self) -> None:
        """End the helper (at the command's exit) and reap it."""
        if not self.alive:
            return
        try:
            os.kill(self.pid, signal.SIGTERM)  # at once, even if still importing
            os.waitpid(self.pid, 0)
        except (OSError, ChildProcessError):  # (or the reader reaped it)
            pass


def _serve_spawned(fd: int, size: int, samples: int) -> None:
    """A spawned helper's entry point: :func:`_serve` on the socket ``fd``."""
    import multiprocessing.connection as mpc

    sys.exit(_serve(mpc.Connection(fd), size, samples))


def _serve(conn, size: int, samples: int) -> int:
    """The helper's life: make the context, answer calls until the pipe closes.

    The calls are those of :meth:`.gl.Server.call`, answered in order:
    ``("ok", value)`` or ``("error", StudioError)``.
    """
    global _lock
    _lock = threading.Lock()  # (forked while the command held it)
    allow_helper(False)  # this process draws itself
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl+C is the command's to handle; its exit ends this
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from . import gl  # numpy and PyOpenGL only: the command's own modules are not needed here

    server = gl.Server()
    try:
        server.prepare(size, samples)
    except Exception:  # noqa: BLE001 - the first draw reports it
        pass
    while True:
        try:
            method, args = conn.recv()
        except (EOFError, OSError):
            return 0
        try:
            reply = ("ok", server.call(method, args))
        except Exception as exc:  # noqa: BLE001 - sent back, raised there
            reply = ("error", exc if isinstance(exc, StudioError) else StudioError(f"{type(exc).__name__}: {exc}"))
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return 0
