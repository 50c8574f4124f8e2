"""Loading of the versioned TOML data files under ``generic_face/`` and ``rules/``.

Each kind of data file names itself and its version at the top::

    format = "face-studio-measures"
    format_version = 1

and its loader declares a :class:`DataFormat`: that name, the newest version
it reads and every key the file may hold, at every level (a
:func:`table`, the :func:`entries` of an array of tables, or
:func:`data_keys` where the keys are themselves data the loader checks).
:func:`load_versioned_toml` refuses a file of another kind, a newer version,
and any key the loader does not know, so a misspelt key is an error naming
the key, the table and the likeliest intended key, never a silent default.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import stat
import tomllib
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Union

from .errors import DataFileError
from .paths import data_root

#: The studio's data files are tens of kilobytes.
MAX_DATA_FILE_BYTES = 16 << 20


def text_from_bytes(data: bytes, where: str, what: str = "data file", max_bytes: int | None = None) -> str:
    """UTF-8 text from bytes (an upload), with the same one-line errors as :func:`read_text`."""
    if max_bytes is not None and len(data) > max_bytes:
        raise DataFileError(f"{where}: {len(data)} bytes is far too large for a {what}")
    try:
        return bytes(data).decode("utf-8")
    except UnicodeDecodeError:
        raise DataFileError(f"{where}: not UTF-8 text (a {what} is text)") from None


def read_bytes(path: str | Path, what: str = "file", max_bytes: int = MAX_DATA_FILE_BYTES) -> bytes:
    """Read a regular file of at most ``max_bytes``, with one-line errors.

    The limit is applied to the bytes actually read (a file that grows, or
    ``/dev/zero``, cannot exhaust memory), and anything but a regular file
    (a FIFO, a device, a socket, a folder) is refused before it is read, so
    nothing blocks or streams forever.

    Raises
    ------
    DataFileError
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer must not wait; fstat then refuses it
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise DataFileError(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise DataFileError(f"{path} is a folder, not a {what}") from None
    except OSError as exc:
        raise DataFileError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise DataFileError(f"{path} is a folder, not a {what}")
        if not stat.S_ISREG(mode):
            raise DataFileError(f"{path} is not a regular file (a pipe, device or socket): the {what} must be a file")
        handle = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with handle:
        return read_stream(handle, path.name, what, max_bytes)


def read_stream(handle: BinaryIO, where: str, what: str, max_bytes: int) -> bytes:
    """At most ``max_bytes`` from a binary stream (standard input, an open file):
    a longer stream is refused after ``max_bytes + 1`` bytes, not read to its end."""
    try:
        data = handle.read(max_bytes + 1)
    except OSError as exc:
        raise DataFileError(f"cannot read {where}: {exc.strerror or exc}") from None
    if data is None:  # a non-blocking stream with nothing to read yet
        data = b""
    if len(data) > max_bytes:
        raise DataFileError(f"{where}: more than {max_bytes:,} bytes is far too large for a {what}")
    return data


def read_text(path: str | Path, what: str = "data file", max_bytes: int | None = None) -> str:
    """Read a UTF-8 text file (:func:`read_bytes`), with one-line errors naming the problem.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for messages ("FDP file").
    max_bytes : int, optional
        Refuse larger files (a guard against feeding in the wrong thing);
        default :data:`MAX_DATA_FILE_BYTES`.

    Raises
    ------
    DataFileError
    """
    path = Path(path)
    raw = read_bytes(path, what, MAX_DATA_FILE_BYTES if max_bytes is None else max_bytes)
    return text_from_bytes(raw, path.name, what)


#: Most digits in a JSON integer: far beyond any coordinate or count (and
#: below Python's 4,300-digit limit for turning text into an int).
MAX_JSON_DIGITS = 30


def _json_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_DIGITS:
        raise ValueError(f"an integer of {len(text)} digits is out of range")
    return int(text)


def _json_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:40]} is out of range")
    return value


def _json_constant(name: str):
    raise ValueError(f"non-finite number {name} in JSON")


def _json_object(pairs: list[tuple[str, Any]]) -> dict:
    doc = {}
    for key, value in pairs:
        if key in doc:
            raise ValueError(f"the key {key[:40]!r} appears twice in one object")
        doc[key] = value
    return doc


def _check_strings(doc: Any, where: str) -> None:
    """Refuse lone surrogates (``"\\ud800"``): they cannot be written as UTF-8
    again, so they would fail a later step, not this one."""
    stack = [doc]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, str):
            try:
                item.encode("utf-8")
            except UnicodeEncodeError:
                raise DataFileError(f"{where}: a string holds a lone surrogate ({item[:20]!r}), not text") from None


def load_json(text: str, where: str) -> Any:
    """Parse JSON from a user, strictly, with one-line errors naming ``where``.

    Refused: malformed or truncated JSON, NaN and infinities, numbers out of
    range (integers of more than :data:`MAX_JSON_DIGITS` digits, floats that
    overflow), a key twice in one object, nesting too deep for the parser,
    strings with lone surrogates.

    Raises
    ------
    DataFileError
    """
    if not text.strip():
        raise DataFileError(f"{where}: empty file")
    try:
        doc = json.loads(text, parse_int=_json_int, parse_float=_json_float, parse_constant=_json_constant,
                         object_pairs_hook=_json_object)
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{where}: malformed or truncated JSON ({exc.msg} at line {exc.lineno}, "
                            f"column {exc.colno})") from None
    except RecursionError:
        raise DataFileError(f"{where}: JSON nested too deeply") from None
    except ValueError as exc:
        raise DataFileError(f"{where}: {exc}") from None
    _check_strings(doc, where)
    return doc


# --- kinds of data file and the keys they hold ---------------------------------
@dataclass(frozen=True)
class Table:
    """A table with a fixed set of keys; ``keys`` maps each to what its value
    holds (a nested :class:`Table`, :class:`Entries` or :class:`DataKeys`),
    or to None for a plain value."""

    keys: Mapping[str, "Node"]


@dataclass(frozen=True)
class Entries:
    """An array of tables (``[[key]]`` or a list of inline tables), each with the
    keys of ``table``; messages name an entry by its ``name_key`` value."""

    name_key: str
    table: Table


@dataclass(frozen=True)
class DataKeys:
    """A table whose keys are data (phoneme symbols, muscle names): its loader
    checks them against their own vocabulary."""


Node = Union[Table, Entries, DataKeys, None]


def table(*keys: str, **nested: Node) -> Table:
    """A :class:`Table` of plain-valued ``keys`` and ``nested`` structured ones."""
    return Table({**dict.fromkeys(keys), **nested})


def entries(name_key: str, *keys: str, **nested: Node) -> Entries:
    """:class:`Entries` named by ``name_key`` (itself a key of each entry)."""
    return Entries(name_key, table(name_key, *keys, **nested))


def data_keys() -> DataKeys:
    """A :class:`DataKeys` node."""
    return DataKeys()


#: Every kind of data file declared so far, by format name (for messages
#: naming what a file of the wrong kind is, and for reading a file as the
#: kind it says it is).
_FORMATS: dict[str, "DataFormat"] = {}


@dataclass(frozen=True)
class DataFormat:
    """One kind of data file: its ``format`` name, the newest ``format_version``
    this release reads, and the keys its loader knows.

    Parameters
    ----------
    name : str
        The ``format`` value files of this kind carry ("face-studio-measures").
    version : int
        The newest ``format_version`` this release reads (older versions are
        read only when listed in ``readable``).
    what : str
        What such a file is, for messages ("the identikit measures").
    keys : Table
        The top-level keys besides ``format`` and ``format_version``.
    readable : tuple of int
        Every version this release reads; default ``(version,)``.
    """

    name: str
    version: int
    what: str
    keys: Table
    readable: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.readable:
            object.__setattr__(self, "readable", (self.version,))
        _FORMATS[self.name] = self

    @property
    def top(self) -> Table:
        """The top-level table, ``format`` and ``format_version`` included."""
        return Table({"format": None, "format_version": None, **self.keys.keys})

    def check_keys(self, doc: Mapping[str, Any], where: str) -> None:
        """Refuse any key of ``doc``, at any level, that this kind does not know.

        Values of an unexpected type are left to the loader, which names what
        it expected there.

        Raises
        ------
        DataFileError
            For the first unknown key (file order), naming it, its table and
            the closest known key.
        """
        _check_node(doc, self.top, where, None, "")

    def header(self) -> str:
        """The TOML lines that open a file of this kind (for the studio's writers)."""
        return f'format = "{self.name}"\nformat_version = {self.version}\n'


def _entry_name(entry: Any, name_key: str, k: int) -> str:
    name = entry.get(name_key) if isinstance(entry, dict) else None
    if isinstance(name, str) or (isinstance(name, int) and not isinstance(name, bool)):
        return str(name)[:40]
    return f"#{k + 1}"


def _check_node(value: Any, node: Node, file: str, head: str | None, path: str) -> None:
    """Check ``value`` against ``node``. Tables outside any array entry are
    named by their TOML header (``[appearance.eyebrow_thickness]``); inside
    an entry, by the entry and a dotted path (``[[muscle]] frontalis.tail``).
    ``head`` is the context after the file name, once inside an entry."""
    if isinstance(node, Table):
        if not isinstance(value, dict):
            return
        check_keys(value, node.keys, f"{file} {head}" if head else (f"{file} [{path}]" if path else file))
        for key, child in node.keys.items():
            if child is None or isinstance(child, DataKeys) or key not in value:
                continue
            sub_path = f"{path}.{key}" if path else key
            if isinstance(child, Table):
                _check_node(value[key], child, file, f"{head}.{key}" if head else None, sub_path)
            elif isinstance(value[key], list):
                for k, entry in enumerate(value[key]):
                    name = _entry_name(entry, child.name_key, k)
                    entry_head = f"{head}.{key} {name}" if head else f"[[{sub_path}]] {name}"
                    _check_node(entry, child.table, file, entry_head, sub_path)


#: Most known keys an unknown-key message lists (a vocabulary of muscle names is long).
MAX_LISTED_KEYS = 24


def check_keys(table: Mapping[str, Any], known: Collection[str], where: str, what: str = "unknown key") -> None:
    """Refuse a key of ``table`` outside ``known``, suggesting the closest known one.

    Parameters
    ----------
    table : mapping
        A table of a data file.
    known : collection of str
        The keys its loader reads (in the order to list them).
    where : str
        The file and table, as messages name them
        ("rules/measures.toml [[measure]] face_width").
    what : str
        What a key outside ``known`` is ("unknown key").

    Raises
    ------
    DataFileError
        ``'unti' in rules/measures.toml [[measure]] face_width: unknown key;
        did you mean 'unit'?`` (or ``...; known keys: a, b, c`` when no known
        key is close).
    """
    for key in table:
        if key not in known:
            shown = str(key)[:60]
            close = difflib.get_close_matches(str(key), [str(k) for k in known], n=1)
            if close:
                hint = f"did you mean '{close[0]}'?"
            else:
                names = [str(k) for k in known]
                hint = "known keys: " + ", ".join(names[:MAX_LISTED_KEYS])
                if len(names) > MAX_LISTED_KEYS:
                    hint += f", ... ({len(names)} in all)"
            raise DataFileError(f"'{shown}' in {where}: {what}; {hint}")


def entry_where(where: str, key: str, name: Any) -> str:
    """How messages name an entry of an array of tables: ``FILE [[key]] name``."""
    return f"{where} [[{key}]] {str(name)[:40]}"


def file_label(path: str | Path) -> str:
    """A data file as messages name it: relative to the data root
    (``rules/measures.toml``) when it lies there, else the path as given."""
    path = Path(path)
    try:
        root = data_root()
        # as given first (a data root of symbolic links stays itself), then resolved
        pairs = ((path.absolute(), root.absolute()), (path.resolve(), root.resolve()))
    except (OSError, RuntimeError, DataFileError):
        return str(path)
    for file, folder in pairs:
        if file.is_relative_to(folder):
            return file.relative_to(folder).as_posix()
    return str(path)


def load_versioned_toml(path: str | Path, kind: DataFormat | None = None) -> dict[str, Any]:
    """Read a TOML data file and check its kind, version and keys.

    Parameters
    ----------
    path : str or Path
        The file to read.
    kind : DataFormat, optional
        What the file must be. Default: the kind the file's ``format`` names,
        among those the studio declares.

    Returns
    -------
    dict
        The parsed document, ``format`` and ``format_version`` included.

    Raises
    ------
    DataFileError
        If the file is missing, not valid TOML, of another kind, of a version
        this release does not read, or holds a key its loader does not know.
    """
    path = Path(path)
    where = file_label(path)
    text = read_text(path, "data file", max_bytes=MAX_DATA_FILE_BYTES)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataFileError(f"{where}: invalid TOML ({exc})") from None
    except ValueError as exc:  # an integer beyond Python's 4,300 digits
        raise DataFileError(f"{where}: invalid TOML ({str(exc).split(';')[0]})") from None
    except RecursionError:
        raise DataFileError(f"{where}: invalid TOML (nested too deeply)") from None
    _check_integers(doc, where)
    kind = _check_kind(doc, kind, where)
    _check_version(doc, kind, where)
    kind.check_keys(doc, where)
    return doc


def _check_kind(doc: dict[str, Any], kind: DataFormat | None, where: str) -> DataFormat:
    name = doc.get("format")
    expected = f'format = "{kind.name}" ({kind.what})' if kind else "format naming its kind of data file"
    if name is None:
        _misspelt_header(doc, kind, "format", where)
        raise DataFileError(f"{where}: missing format; expected {expected}")
    if not isinstance(name, str):
        raise DataFileError(f"{where}: format must be the name of a kind of data file; expected {expected}")
    if kind is None:
        if name not in _FORMATS:
            raise DataFileError(f"{where}: unknown format {name[:60]!r}; known: {', '.join(sorted(_FORMATS))}")
        return _FORMATS[name]
    if name != kind.name:
        other = _FORMATS.get(name)
        what = f"a {name} file ({other.what})" if other else f"of unknown format {name[:60]!r}"
        raise DataFileError(f"{where} is {what}, not a {kind.name} file ({kind.what})")
    return kind


def _misspelt_header(doc: dict[str, Any], kind: DataFormat | None, key: str, where: str) -> None:
    """A missing ``format`` or ``format_version`` that is only misspelt is named as such."""
    known = kind.top.keys if kind else ("format", "format_version")
    for other in doc:
        if other not in known and difflib.get_close_matches(other, [key], n=1):
            check_keys({other: None}, known, where)


def _check_version(doc: dict[str, Any], kind: DataFormat, where: str) -> None:
    version = doc.get("format_version")
    if version is None:
        _misspelt_header(doc, kind, "format_version", where)
        raise DataFileError(f"{where}: missing format_version ({kind.name} is at version {kind.version})")
    if isinstance(version, bool) or not isinstance(version, int) or version not in kind.readable:
        newer = (isinstance(version, int) and not isinstance(version, bool) and version > kind.version)
        shown = f"{version!r:.40}"
        raise DataFileError(
            f"{where}: unknown format_version {shown} of {kind.name} (this release reads "
            f"{', '.join(map(str, kind.readable))}{'; the file is from a newer release' if newer else ''})")


#: Largest integer a data file may hold: one that still converts to a float
#: (the checks of each value then name what is wrong with it).
MAX_DATA_INT = 10**300


def _check_integers(doc: Any, where: str) -> None:
    """Refuse integers no data file needs (TOML reads any size; a float of one overflows)."""
    stack = [doc]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, int) and not isinstance(item, bool) and abs(item) > MAX_DATA_INT:
            raise DataFileError(f"{where}: an integer of {len(str(abs(item)))} digits is out of range")


def require(table: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    """Fetch ``table[key]`` and check its type, naming ``where`` in the error."""
    if not isinstance(table, dict):
        raise DataFileError(f"{where}: expected a table of settings, not {type(table).__name__} {table!r:.40}")
    if key not in table:
        raise DataFileError(f"{where}: missing '{key}'")
    value = table[key]
    # bool is an int subclass: never accept it where a number is wanted.
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise DataFileError(f"{where}: '{key}' has the wrong type")
    if not isinstance(value, kind):
        raise DataFileError(f"{where}: '{key}' has the wrong type")
    return value


def named_tables(doc: dict[str, Any], key: str, where: str) -> list[tuple[str, str, dict[str, Any]]]:
    """The ``[[key]]`` tables of a data file, each with its ``name``.

    Returns
    -------
    list of (label, name, table)
        ``label`` names the table in error messages ("FILE: key NAME").
    """
    entries = doc.get(key)
    if not isinstance(entries, list) or not entries:
        raise DataFileError(f"{where}: no [[{key}]] tables")
    out = []
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise DataFileError(f"{where}: {key} #{k + 1}: not a table")
        name = require(entry, "name", str, f"{where}: {key} #{k + 1}")
        out.append((f"{where}: {key} {name}", name, entry))
    return out
