"""Loading of the versioned TOML data files under ``generic_face/`` and ``rules/``."""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any, BinaryIO

from .errors import DataFileError

#: The only data-file format version this release understands.
SUPPORTED_FORMAT_VERSION = 1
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


def load_versioned_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML data file and check its ``format_version``.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    dict
        The parsed document, ``format_version`` included.

    Raises
    ------
    DataFileError
        If the file is missing, not valid TOML, or of an unknown version.
    """
    path = Path(path)
    text = read_text(path, "data file", max_bytes=MAX_DATA_FILE_BYTES)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataFileError(f"{path.name}: invalid TOML ({exc})") from None
    except ValueError as exc:  # an integer beyond Python's 4,300 digits
        raise DataFileError(f"{path.name}: invalid TOML ({str(exc).split(';')[0]})") from None
    except RecursionError:
        raise DataFileError(f"{path.name}: invalid TOML (nested too deeply)") from None
    _check_integers(doc, path.name)
    version = doc.get("format_version")
    if version is None:
        raise DataFileError(f"{path.name}: missing format_version")
    if version != SUPPORTED_FORMAT_VERSION:
        raise DataFileError(
            f"{path.name}: unknown format_version {version!r} "
            f"(this release reads {SUPPORTED_FORMAT_VERSION})"
        )
    return doc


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
