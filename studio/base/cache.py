"""Built models, cached on disk: what is derived from the shipped data is built once.

The facial database, the FDP model and the photo encoder are the same on
every run for the same data and code, and take seconds to build. Each is
stored as an *artifact*: a ``.npz`` file of arrays, named by what it is and
a content hash of everything it is built from (the data files, the source
of the modules that build it, numpy's version). A changed input gives a
new name, so a stale artifact is never read; it stays until
``face-studio cache --clear``.

Where: ``$FACE_STUDIO_CACHE`` (the CLI's ``--cache DIR`` sets it for the
command and its worker processes), else the user cache folder
(``platformdirs.user_cache_dir("face-studio")``, e.g. ``~/.cache/face-studio``).

Safety:

- an artifact holds its key, its format version and the SHA-256 of each of
  its arrays; one that does not match (truncated, damaged, of another
  version) is rebuilt, with one warning;
- writes are atomic (a temporary file, then a rename), and a lock file per
  artifact makes a second process that wants it at the same time wait for
  the first and read its result (crowd workers, app sessions);
- a cache folder that cannot be written is not an error: the artifact is
  built in memory, with one warning per process.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .atomic import TEMP_PREFIX, write_bytes_atomic
from .threads import one_blas_thread

log = logging.getLogger(__name__)

#: Environment variable naming the cache folder (set by ``--cache DIR``).
CACHE_ENV = "FACE_STUDIO_CACHE"
FORMAT = "face-studio-cache"
FORMAT_VERSION = 1
SUFFIX = ".npz"
_META = "__meta__"
#: Longest wait for another process building the same artifact, s (the slowest, the encoder, takes ~11 s here; a slow machine under load many times that).
LOCK_TIMEOUT_S = 600.0

#: Called with a line for the user when an artifact is built (the CLI prints it).
_reporter: Callable[[str], None] | None = None
_warned: set[str] = set()


def set_reporter(report: Callable[[str], None] | None) -> None:
    """Who hears "building X once" and the cache's warnings (the CLI: standard error)."""
    global _reporter
    _reporter = report


def _say(message: str, warning: bool = False, once: str | None = None) -> None:
    if once is not None:
        if once in _warned:
            return
        _warned.add(once)
    if _reporter is not None:
        _reporter(("warning: " if warning else "") + message)
    elif warning:
        log.warning(message)
    else:
        log.info(message)


def cache_dir() -> Path:
    """The cache folder (which need not exist yet)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("face-studio", appauthor=False))


#: digests of files read in this process, by path and stat (the ICT archive is an input of several artifacts)
_digests: dict[tuple, str] = {}


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (once per process while the file is unchanged)."""
    st = os.stat(path)
    key = (os.fspath(path), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _digests:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _digests[key] = h.hexdigest()
    return _digests[key]


def artifact_key(name: str, version: int, files: Iterable[str | Path] = (), modules: Iterable = (),
                 parts: Iterable = ()) -> str:
    """The content hash an artifact is named by.

    Parameters
    ----------
    name : str
        What it is (``"database"``).
    version : int
        The artifact's own layout version (raise it when its arrays change meaning).
    files : paths
        Data files it is built from.
    modules : modules
        Modules whose source builds it (their files are hashed).
    parts : JSON-compatible values
        Anything else it depends on (parameters, other artifacts' keys).
    """
    h = hashlib.sha256()
    h.update(json.dumps([FORMAT, FORMAT_VERSION, name, version, np.__version__], sort_keys=True).encode())
    for path in files:
        h.update(b"file\0" + Path(path).name.encode() + b"\0" + file_digest(path).encode())
    for module in modules:
        h.update(b"module\0" + module.__name__.encode() + b"\0" + file_digest(module.__file__).encode())
    for part in parts:
        h.update(b"part\0" + json.dumps(part, sort_keys=True).encode())
    return h.hexdigest()


def array_digest(*arrays: np.ndarray) -> str:
    """SHA-256 of arrays' dtypes, shapes and bytes (an artifact's inputs given as arrays)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def artifact_path(name: str, key: str, folder: Path | None = None) -> Path:
    return (folder or cache_dir()) / f"{name}-{key[:24]}{SUFFIX}"


def _array_digest(a: np.ndarray) -> str:
    # the array's own memory, not a copy of it (52 MB for the generic face)
    a = np.ascontiguousarray(a)
    return hashlib.sha256(a.view(np.uint8).reshape(-1) if a.size else b"").hexdigest()


def _encode(name: str, key: str, arrays: dict[str, np.ndarray]) -> bytes:
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "name": name, "key": key,
            "arrays": {k: {"sha256": _array_digest(v), "dtype": str(v.dtype), "shape": list(v.shape)}
                       for k, v in arrays.items()}}
    buf = io.BytesIO()
    np.savez(buf, **arrays, **{_META: np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)})
    return buf.getvalue()


class DamagedArtifact(Exception):
    """An artifact file that is not what its name says (the reason is the message)."""


def _decode(path: Path, name: str, key: str) -> dict[str, np.ndarray]:
    try:
        z = _read_members(path)
        if z is None:  # not as this module writes them: numpy's own reader
            # (read whole, then parsed: numpy leaves the file open when its zip is damaged)
            with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as npz:
                z = {k: npz[k] for k in npz.files}
        if _META not in z:
            raise DamagedArtifact("no header")
        meta = json.loads(bytes(z[_META]).decode())
        if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
            raise DamagedArtifact(f"format {meta.get('format')!r} version {meta.get('format_version')!r}, "
                                  f"this release reads {FORMAT} {FORMAT_VERSION}")
        if meta.get("name") != name or meta.get("key") != key:
            raise DamagedArtifact("built from other inputs than its name says")
        if set(meta.get("arrays", {})) != set(z) - {_META}:
            raise DamagedArtifact("arrays missing or added")
        out = {}
        for k, info in meta["arrays"].items():
            a = z[k]
            if _array_digest(a) != info.get("sha256"):
                raise DamagedArtifact(f"array {k!r} does not match its checksum")
            out[k] = a
        return out
    except DamagedArtifact:
        raise
    except Exception as exc:  # noqa: BLE001 - BadZipFile, OSError, ValueError...: any unreadable file is damaged
        raise DamagedArtifact(f"unreadable ({type(exc).__name__}: {exc})") from None


def _read_members(path: Path) -> dict[str, np.ndarray] | None:
    """The arrays of an uncompressed ``.npz``, each read straight from the file into
    a new array; None for a file laid out otherwise (compressed members, an
    ``.npy`` format version other than 1 or 2).

    numpy's reader goes through zipfile's buffered, CRC-checked reads and copies
    once more: 0.2 s for the 52 MB generic face, which every command loads; this
    takes a third of that. Damage is found by the arrays' checksums in the header
    (:func:`_decode`), as before.
    """
    import struct
    import zipfile

    fmt = np.lib.format
    out: dict[str, np.ndarray] = {}
    with open(path, "rb") as f:
        with zipfile.ZipFile(f) as z:  # (the central directory only)
            infos = z.infolist()
        size = os.fstat(f.fileno()).st_size
        for info in infos:
            if info.compress_type != zipfile.ZIP_STORED or not info.filename.endswith(".npy"):
                return None
            f.seek(info.header_offset)
            local = f.read(30)
            if len(local) != 30 or local[:4] != b"PK\x03\x04":
                raise DamagedArtifact(f"member {info.filename!r} has no local header")
            name_length, extra_length = struct.unpack("<HH", local[26:30])
            start = info.header_offset + 30 + name_length + extra_length
            f.seek(start)
            version = fmt.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = fmt.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = fmt.read_array_header_2_0(f)
            else:
                return None
            if dtype.hasobject:
                raise DamagedArtifact(f"member {info.filename!r} holds Python objects")
            count = int(np.prod(shape, dtype=np.int64))
            if f.tell() + count * dtype.itemsize != start + info.file_size or start + info.file_size > size:
                raise DamagedArtifact(f"member {info.filename!r} is not the size its header says")
            flat = np.empty(count, dtype=dtype)
            if f.readinto(flat.view(np.uint8)) != flat.nbytes:
                raise DamagedArtifact(f"member {info.filename!r} is cut short")
            a = flat.reshape(shape[::-1]).transpose() if fortran else flat.reshape(shape)
            out[info.filename[:-4]] = a
    return out


@contextlib.contextmanager
def _locked(folder: Path, name: str):
    """An exclusive lock on ``folder/.NAME.lock`` (waits for another builder)."""
    path = folder / f".{name}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + LOCK_TIMEOUT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"another process has held {path} for {LOCK_TIMEOUT_S:g} s") from None
                time.sleep(0.1)
        yield
    finally:
        os.close(fd)  # releases the lock


@dataclass(frozen=True)
class Artifact:
    """What an artifact is: its name, key, and how to build its arrays."""

    name: str
    key: str
    build: Callable[[], dict[str, np.ndarray]]
    what: str  #: for messages: "the facial database (500 faces)"
    seconds: float = 0.0  #: about how long building takes, for the message


def load_or_build(artifact: Artifact) -> dict[str, np.ndarray]:
    """The artifact's arrays: read from the cache, or built (and stored)."""
    folder = cache_dir()
    path = artifact_path(artifact.name, artifact.key, folder)
    if path.is_file():
        try:
            return _decode(path, artifact.name, artifact.key)
        except DamagedArtifact:
            pass  # looked at again under the lock (another process may be replacing it), and said then
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = _locked(folder, artifact.name)
        lock.__enter__()
    except OSError as exc:
        _say(f"cache folder {folder} cannot be written ({exc.strerror or exc}): models are built in memory "
             f"on every run (set {CACHE_ENV} or --cache DIR to a writable folder)", warning=True, once=str(folder))
        return _build(artifact, None)
    try:
        if path.is_file():  # another process built it while this one waited
            try:
                return _decode(path, artifact.name, artifact.key)
            except DamagedArtifact as exc:
                _say(f"cache file {path} is damaged ({exc}): rebuilding it", warning=True)
        return _build(artifact, path)
    finally:
        lock.__exit__(None, None, None)


def _build(artifact: Artifact, path: Path | None) -> dict[str, np.ndarray]:
    about = f" (about {artifact.seconds:.0f} s)" if artifact.seconds >= 1 else ""
    where = f"; cached in {path.parent}" if path is not None else ""
    _say(f"building {artifact.what} once{about}{where}")
    start = time.perf_counter()
    # on one BLAS thread: an SVD's last bits depend on the thread count, and an
    # artifact must be the same whichever process built it (a crowd worker runs
    # on one thread, a command on the machine's default)
    with one_blas_thread():
        arrays = {k: np.asarray(v) for k, v in artifact.build().items()}
    log.info("built %s in %.1f s", artifact.name, time.perf_counter() - start)
    if path is not None:
        try:
            write_bytes_atomic(path, _encode(artifact.name, artifact.key, arrays))
        except OSError as exc:
            _say(f"cache folder {path.parent} cannot be written ({exc.strerror or exc}): built in memory",
                 warning=True, once=str(path.parent))
    return arrays


@dataclass(frozen=True)
class CachedFile:
    """One artifact file in the cache folder."""

    path: Path
    name: str
    size: int
    key: str  #: as recorded inside ("" when unreadable)
    valid: bool


def cached_files(folder: Path | None = None) -> list[CachedFile]:
    """The artifacts in the cache folder (the studio's files only), by name."""
    folder = folder or cache_dir()
    if not folder.is_dir():
        return []
    out = []
    for p in sorted(folder.glob(f"*-*{SUFFIX}")):
        name = p.name[: -len(SUFFIX)].rsplit("-", 1)[0]
        key, valid = "", False
        try:
            with np.load(io.BytesIO(p.read_bytes()), allow_pickle=False) as z:
                meta = json.loads(bytes(z[_META]).decode())
            key = str(meta.get("key", ""))
            valid = meta.get("format") == FORMAT and meta.get("name") == name and p.name == artifact_path(
                name, key, folder).name
            if valid:
                _decode(p, name, key)
        except Exception:  # noqa: BLE001 - any unreadable file is listed as damaged
            valid = False
        out.append(CachedFile(p, name, p.stat().st_size, key, valid))
    return out


def clear_cache(folder: Path | None = None) -> list[Path]:
    """Remove the studio's artifacts (and their lock and temporary files) from the
    cache folder; nothing else in it is touched. Returns what was removed."""
    folder = folder or cache_dir()
    removed = []
    if not folder.is_dir():
        return removed
    for p in sorted(folder.iterdir()):
        ours = (p.suffix == SUFFIX and "-" in p.stem) or (p.name.startswith(".") and p.name.endswith(".lock")) \
            or p.name.startswith(TEMP_PREFIX)
        if ours and p.is_file() and not p.is_symlink():
            p.unlink()
            removed.append(p)
    return removed

