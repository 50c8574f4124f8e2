"""Loading of the versioned TOML data files under ``generic_face/`` and ``rules/``."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ..errors import DataFileError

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


def read_text(path: str | Path, what: str = "data file", max_bytes: int | None = None) -> str:
    """Read a UTF-8 text file, with one-line errors naming the problem.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for messages ("FDP file").
    max_bytes : int, optional
        Refuse larger files (a guard against feeding in the wrong thing).

    Raises
    ------
    DataFileError
    """
    path = Path(path)
    try:
        if max_bytes is not None and path.stat().st_size > max_bytes:
            raise DataFileError(f"{path.name}: {path.stat().st_size} bytes is far too large for a {what}")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DataFileError(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise DataFileError(f"{path} is a folder, not a {what}") from None
    except OSError as exc:
        raise DataFileError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DataFileError(f"{path.name}: not UTF-8 text (a {what} is text)") from None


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
    version = doc.get("format_version")
    if version is None:
        raise DataFileError(f"{path.name}: missing format_version")
    if version != SUPPORTED_FORMAT_VERSION:
        raise DataFileError(
            f"{path.name}: unknown format_version {version!r} "
            f"(this release reads {SUPPORTED_FORMAT_VERSION})"
        )
    return doc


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
