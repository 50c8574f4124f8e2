"""Where a command may write: the studio never deletes or replaces what it did not write.

The rule, for every command that writes files:

- An output **folder** (``--out DIR``) is used when it does not exist yet
  (it is created), is empty, or holds only the same command's own earlier
  output; otherwise the command is refused before any work starts, unless
  ``force`` (``--force``) is given. Own earlier output is recognised by the
  marker file :data:`MARKER` that every run leaves in its folder: it lists
  each file the run wrote with its size and SHA-256. A folder is that
  command's own output when, apart from the marker, it holds nothing but
  files the marker lists, unchanged. Such a folder is replaced by the new
  run's output as a whole; with ``force`` the new files are added beside
  whatever else is there (files of the same names are replaced, nothing
  else is touched). A symbolic link to a folder is written through, never
  replaced; a file, or a link to one, is never taken for a folder.
- An output **file** (``--out clip.mp4``) must not exist yet, unless
  ``force`` is given (then it is replaced; a link is replaced by the file,
  its target is untouched).
- Names the user gives (``--name``) are file names, never paths
  (:func:`check_name`).

Everything is checked when the target is made (before slow work), staged
under temporary names (:data:`~studio.base.atomic.TEMP_PREFIX`) and renamed
into place only when the whole job succeeded, so a failed or killed run
leaves nothing behind but temporaries, which the next run in that folder
removes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from .errors import StudioError
from .atomic import TEMP_PREFIX, remove_stale_temporaries, remove_tree, temporary_sibling, write_bytes_atomic

#: The marker file of an output folder (hidden: ``ls`` shows the outputs only).
MARKER = ".face-studio-output.json"
MARKER_FORMAT = "face-studio-output"
MARKER_VERSION = 1
#: A marker lists a few thousand files at most: anything larger is not one.
MARKER_MAX_BYTES = 64 << 20
def _path_text(path, what: str) -> Path:
    text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else None
    if not isinstance(text, str) or not text.strip():
        raise StudioError(f"{what}: give a path")
    if "\0" in text:
        raise StudioError(f"{what} {text[:80]!r}: a path cannot hold a NUL character")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise StudioError(f"{what} {text[:80]!r}: not a valid file name in this system's encoding") from None
    return Path(text)


def _check_writable(folder: Path, what: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder`` (an existing folder
    that ``path``, the user's output, is or will be in)."""
    probe = temporary_sibling(folder / "x")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise StudioError(f"cannot write to {what} {path}: {exc.strerror or exc}") from None


def _nearest_existing(path: Path, what: str) -> tuple[Path, list[Path]]:
    """The closest existing ancestor of a path to create, and the folders to create below it."""
    missing = []
    parent = path.parent if str(path.parent) else Path(".")
    while not os.path.lexists(parent):
        missing.append(parent)
        if parent.parent == parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise StudioError(f"{what} {path}: {parent} is a file, not a folder")
    return parent, list(reversed(missing))


def _make_parents(folders: list[Path]) -> list[Path]:
    made = []
    try:
        for folder in folders:
            os.mkdir(folder)
            made.append(folder)
    except OSError as exc:
        _remove_empty(made)
        raise StudioError(f"cannot create {folder}: {exc.strerror or exc}") from None
    return made


def _remove_empty(folders: list[Path]) -> None:
    for folder in reversed(folders):
        with contextlib.suppress(OSError):
            os.rmdir(folder)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _tree_files(root: Path, skip_top: tuple[str, ...] = ()) -> tuple[dict[str, Path], list[str]]:
    """Regular files below ``root`` by relative POSIX path, and what is not a
    regular file or folder (links, sockets...) by relative path."""
    files, odd = {}, []
    for top, dirs, names in os.walk(root, followlinks=False):
        rel_top = Path(top).relative_to(root)
        for name in list(dirs):
            p = Path(top) / name
            if rel_top == Path(".") and (name in skip_top or name.startswith(TEMP_PREFIX)):
                dirs.remove(name)
            elif p.is_symlink():
                odd.append((rel_top / name).as_posix())
                dirs.remove(name)
        for name in names:
            if rel_top == Path(".") and (name in skip_top or name.startswith(TEMP_PREFIX)):
                continue
            p = Path(top) / name
            rel = (rel_top / name).as_posix()
            if p.is_symlink() or not p.is_file():
                odd.append(rel)
            else:
                files[rel] = p
    return files, odd


def _read_marker(folder: Path) -> dict | None:
    """The marker's document, or None when there is none or it is not one of ours."""
    path = folder / MARKER
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > MARKER_MAX_BYTES:
            return None
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if (not isinstance(doc, dict) or doc.get("format") != MARKER_FORMAT or doc.get("format_version") != MARKER_VERSION
            or not isinstance(doc.get("command"), str) or not isinstance(doc.get("files"), dict)):
        return None
    for entry in doc["files"].values():
        if not (isinstance(entry, dict) and isinstance(entry.get("bytes"), int)
                and isinstance(entry.get("sha256"), str)):
            return None
    return doc


def _unchanged(path: Path, entry: dict) -> bool:
    try:
        return path.stat().st_size == entry["bytes"] and _digest(path) == entry["sha256"]
    except OSError:
        return False


def _marker_bytes(command: str, files: dict[str, Path]) -> bytes:
    doc = {"format": MARKER_FORMAT, "format_version": MARKER_VERSION, "command": command,
           "note": "written by Face Studio: the files its last run wrote here; a later run of the same "
                   "command replaces them only while this folder holds nothing else",
           "files": {rel: {"bytes": p.stat().st_size, "sha256": _digest(p)} for rel, p in sorted(files.items())}}
    return (json.dumps(doc, indent=1) + "\n").encode()


@dataclass
class OutputFolder:
    """A command's output folder, checked when made (before the work starts).

    Parameters
    ----------
    path : str or Path
        The folder (``--out``).
    command : str
        The command writing it (``calibrate``): its marker names it.
    force : bool
        Add to a non-empty folder that is not the command's own output.

    Raises
    ------
    StudioError
        One line: the path is a file, a broken link, not writable, or a
        non-empty folder of someone else's (without ``force``).
    """

    path: Path
    command: str
    force: bool = False
    what: str = "output folder"
    existed: bool = field(init=False, default=False)
    previous: dict = field(init=False, default_factory=dict)
    _parents: list = field(init=False, default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self.path = _path_text(self.path, self.what)
        p = self.path
        if p.is_symlink() and not p.exists():
            raise StudioError(f"{self.what} {p} is a broken symbolic link")
        if p.exists() and not p.is_dir():
            raise StudioError(f"{self.what} {p} is a file, not a folder")
        if not p.is_dir():
            existing, self._parents = _nearest_existing(p, self.what)
            remove_stale_temporaries(existing)
            _check_writable(existing, self.what, p)
            return
        self.existed = True
        remove_stale_temporaries(p)
        live = [e.name for e in os.scandir(p) if e.name.startswith(TEMP_PREFIX)]
        if live:
            raise StudioError(f"{self.what} {p} is being written by another run ({live[0]}); wait for it")
        _check_writable(p, self.what, p)
        entries = [e.name for e in os.scandir(p) if e.name != MARKER]
        if not entries:
            return
        marker = _read_marker(p)
        if marker is not None and marker["command"] == self.command:
            files, odd = _tree_files(p, (MARKER,))
            listed = marker["files"]
            # the earlier run's files still there, unchanged: this run may replace them
            self.previous = {rel: listed[rel] for rel, path in files.items()
                             if rel in listed and _unchanged(path, listed[rel])}
            if not odd and len(self.previous) == len(files):
                return
        if self.force:
            return
        example = sorted(entries)[0]
        raise StudioError(
            f"{self.what} {p} is not empty ({len(entries)} entr{'y' if len(entries) == 1 else 'ies'}, e.g. "
            f"{example!r}) and is not an earlier "
            f"output of '{self.command}': use a new or empty folder, or --force to add to it (files of the "
            f"same names are replaced, nothing else is touched)")

    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """Yield a staging folder to write the output into; on success it
        becomes the folder's content (see the module's rule), on failure it
        is removed and nothing else has changed."""
        made = _make_parents(self._parents) if not self.existed else []
        base = self.path if self.existed else (self.path.parent if str(self.path.parent) else Path("."))
        stage = temporary_sibling(base / "x")
        try:
            os.mkdir(stage)
        except OSError as exc:
            _remove_empty(made)
            raise StudioError(f"cannot write to {self.what} {self.path}: {exc.strerror or exc}") from None
        try:
            yield stage
            if self.existed:
                self._commit_into(stage)
            else:
                files, _ = _tree_files(stage)
                write_bytes_atomic(stage / MARKER, _marker_bytes(self.command, files))
                os.rename(stage, self.path)
        except BaseException:
            remove_tree(stage)
            _remove_empty(made)
            raise

    def _commit_into(self, stage: Path) -> None:
        p = self.path
        names = sorted(os.listdir(stage))
        own_tops = {rel.split("/", 1)[0] for rel in self.previous}
        for name in names:  # check every clash before the first rename
            dst = p / name
            if dst.is_dir() and not dst.is_symlink() and name not in own_tops:
                raise StudioError(f"{self.what} {p}: {name!r} is a folder that this run would replace")
        trash = temporary_sibling(p / "x")
        try:
            for name in names:
                src, dst = stage / name, p / name
                if dst.is_dir() and not dst.is_symlink():
                    trash.mkdir(exist_ok=True)
                    os.rename(dst, trash / name)
                os.replace(src, dst)
            # the earlier run's files this one did not write again: its own, unchanged
            for rel, entry in self.previous.items():
                top = rel.split("/", 1)[0]
                old = p / rel
                if top not in names and old.is_file() and not old.is_symlink() and _unchanged(old, entry):
                    old.unlink()
                    parent = old.parent
                    while parent != p and parent.is_dir() and not any(parent.iterdir()):
                        parent.rmdir()
                        parent = parent.parent
            written = {}
            for name in names:
                dst = p / name
                if dst.is_dir() and not dst.is_symlink():
                    written.update({f"{name}/{rel}": path for rel, path in _tree_files(dst)[0].items()})
                else:
                    written[name] = dst
            write_bytes_atomic(p / MARKER, _marker_bytes(self.command, written))
        finally:
            remove_tree(trash)
            remove_tree(stage)


@dataclass
class OutputFile:
    """A command's output file, checked when made (before the work starts).

    Parameters
    ----------
    path : str or Path
    force : bool
        Replace an existing file (never a folder).
    suffixes : tuple of str, optional
        Allowed suffixes (lower case, with the dot).
    """

    path: Path
    force: bool = False
    suffixes: tuple[str, ...] | None = None
    what: str = "output file"
    _parents: list = field(init=False, default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self.path = _path_text(self.path, self.what)
        p = self.path
        if not p.name or p.name in (".", ".."):
            raise StudioError(f"{self.what} {p}: give a file name")
        if self.suffixes is not None and p.suffix.lower() not in self.suffixes:
            choices = f"a {self.suffixes[0]} file" if len(self.suffixes) == 1 else ", ".join(self.suffixes)
            raise StudioError(f"{self.what} {p.name}: use {choices}")
        if p.is_dir():
            raise StudioError(f"{self.what} {p} is a folder")
        if os.path.lexists(p) and not self.force:
            kind = "a symbolic link" if p.is_symlink() else "a file"
            raise StudioError(f"{self.what} {p} exists ({kind}): choose a new name, or --force to replace it")
        if len(p.name.encode("utf-8", "surrogateescape")) > 255:
            raise StudioError(f"{self.what} {p.name[:40]}...: a file name has at most 255 bytes")
        existing, self._parents = _nearest_existing(p, self.what)
        if not self._parents:
            remove_stale_temporaries(existing)
        _check_writable(existing, self.what, p)

    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """Yield a temporary path to write to; renamed to :attr:`path` on success."""
        made = _make_parents(self._parents)
        tmp = temporary_sibling(self.path)
        try:
            yield tmp
            if not tmp.exists():
                raise StudioError(f"{self.path.name}: nothing was written")
            os.replace(tmp, self.path)
        except BaseException:
            remove_tree(tmp)
            _remove_empty(made)
            raise

    def scratch(self, suffix: str = "") -> Path:
        """A temporary path beside the output for intermediate files (call
        inside :meth:`writing`; the caller removes it; a killed run's is
        removed by the next run there)."""
        return Path(str(temporary_sibling(self.path)) + suffix)
