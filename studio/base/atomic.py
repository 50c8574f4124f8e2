"""Atomic file output: results appear whole or not at all.

Files are written under a temporary name in the destination folder and
renamed into place; a failure removes the temporary. Every temporary name
starts with :data:`TEMP_PREFIX` and carries the writing process's id, so a
later run can recognise (and remove) what a killed one left behind. What a
*command* may write where, and how a folder is staged and committed, is
:mod:`studio.base.output`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator

#: Every temporary file or folder the studio makes: ``.face-studio-tmp-PID-XXXXXXXX``.
#: Short and independent of the final name, so a final name of 255 bytes still
#: has a temporary one.
TEMP_PREFIX = ".face-studio-tmp-"


def temporary_sibling(final: str | Path) -> Path:
    """A fresh temporary path in ``final``'s folder (not created), with
    ``final``'s suffix when it is short (writers that go by the suffix)."""
    final = Path(final)
    suffix = final.suffix if len(final.suffix) <= 8 and final.suffix[1:].isalnum() else ""
    return final.parent / f"{TEMP_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def stale_temporaries(folder: str | Path) -> list[Path]:
    """Temporaries in ``folder`` (not below it) whose writing process is gone:
    what a run killed with ``kill -9`` left. A live process's are not listed."""
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    stale = []
    for entry in entries:
        if not entry.name.startswith(TEMP_PREFIX):
            continue
        pid_text = entry.name[len(TEMP_PREFIX):].split("-", 1)[0]
        if not pid_text.isdigit() or not _pid_alive(int(pid_text)):
            stale.append(Path(entry.path))
    return stale


def remove_stale_temporaries(folder: str | Path) -> int:
    """Remove :func:`stale_temporaries` of ``folder``; returns how many."""
    stale = stale_temporaries(folder)
    for path in stale:
        remove_tree(path)
    return len(stale)


def remove_tree(path: str | Path) -> None:
    """Remove a file, link or folder the studio made (missing is fine)."""
    path = Path(path)
    if path.is_symlink() or path.is_file():
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    elif path.is_dir():
        shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def atomic_path(final: str | Path) -> Iterator[str]:
    """Yield a temporary file path; rename it to ``final`` on success."""
    final = Path(final)
    tmp = temporary_sibling(final)
    try:
        yield str(tmp)
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_bytes_atomic(final: str | Path, data: bytes) -> Path:
    """Write bytes to ``final`` atomically (replacing a file of that name:
    a serializer's contract; commands check their targets first, see
    :mod:`studio.base.output`)."""
    with atomic_path(final) as tmp:
        Path(tmp).write_bytes(data)
    return Path(final)
