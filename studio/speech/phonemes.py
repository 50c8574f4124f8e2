"""espeak-ng phonemes to MPEG-4 visemes (``generic_face/phonemes.toml``)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..base.errors import DataFileError
from ..base.datafile import DataFormat, data_keys, file_label, load_versioned_toml, require, table
from ..base.paths import generic_face_dir

FILE_NAME = "phonemes.toml"
#: The kind of ``generic_face/phonemes.toml``: the keys of [prefix] and
#: [diphthong] are phoneme symbols, those of [dominance.*] viseme numbers.
FORMAT = DataFormat("face-studio-phonemes", 1, "the phoneme-to-viseme table", table(
    "pause", "transparent", "ignore_pattern", "jaw_faps", "closing", "closing_to_end", "voiceless_closing",
    diphthong=data_keys(), prefix=data_keys(), dominance=table(lips=data_keys(), jaw=data_keys())))
#: What :meth:`PhonemeTable.viseme` gives for silence and for a sound that takes its neighbours' shape.
PAUSE, TRANSPARENT, IGNORED = 0, -1, -2


@dataclass(frozen=True)
class PhonemeTable:
    """The phoneme-to-viseme rules."""

    pause: frozenset[str]
    transparent: frozenset[str]
    ignore: re.Pattern
    prefixes: tuple[tuple[str, int], ...]  #: longest first
    dominance: dict[str, dict[int, float]]  #: articulator ("lips", "jaw") -> viseme (0 = rest) -> dominance
    jaw_faps: tuple[int, ...]  #: the FAPs the jaw's dominance blends (the lips' blend the others)
    closing: frozenset[int] = frozenset()  #: visemes that must reach their full shape at their centre
    diphthongs: tuple[tuple[str, tuple[int, int]], ...] = ()  #: prefix -> (first half, second half), longest first
    closing_to_end: tuple[str, ...] = ()  #: prefixes of closing sounds shut to their end (nasals: m)
    voiceless_closing: tuple[str, ...] = ()  #: prefixes of closing sounds shut before their segment (p)

    def viseme(self, symbol: str) -> int:
        """1-14, :data:`PAUSE`, :data:`TRANSPARENT` (no shape of its own, or not
        known: the neighbours' shape is the safe guess) or :data:`IGNORED`."""
        if symbol in self.pause:
            return PAUSE
        if self.ignore.match(symbol):
            return IGNORED
        if symbol in self.transparent:
            return TRANSPARENT
        for prefix, number in self.prefixes:
            if symbol.startswith(prefix):
                return number
        return TRANSPARENT

    def glide(self, symbol: str) -> tuple[int, int] | None:
        """The two visemes of a gliding vowel (diphthong), or None."""
        for prefix, pair in self.diphthongs:
            if symbol.startswith(prefix):
                return pair
        return None

    def known(self, symbol: str) -> bool:
        """Whether a rule of the table names this symbol (else it is taken as transparent)."""
        return (symbol in self.pause or symbol in self.transparent or bool(self.ignore.match(symbol))
                or any(symbol.startswith(p) for p, _ in self.prefixes))


def parse_phoneme_table(doc: dict, where: str = f"generic_face/{FILE_NAME}") -> PhonemeTable:
    """Validate the table (visemes 1-14, each articulator's dominance for 0-14)."""
    prefixes = require(doc, "prefix", dict, where)
    for p, n in prefixes.items():
        if not isinstance(n, int) or not 1 <= n <= 14:
            raise DataFileError(f"{where}: prefix {p!r} maps to {n!r}; visemes are 1..14")
    dom = require(doc, "dominance", dict, where)
    dominance = {}
    for articulator in ("lips", "jaw"):
        table = dom.get(articulator)
        if not isinstance(table, dict):
            raise DataFileError(f"{where}: dominance.{articulator} is missing")
        try:
            values = {int(k): float(v) for k, v in table.items()}
        except (TypeError, ValueError):
            raise DataFileError(f"{where}: dominance.{articulator}: keys are viseme numbers 0..14") from None
        if sorted(values) != list(range(15)) or not all(v > 0 for v in values.values()):
            raise DataFileError(f"{where}: dominance.{articulator} must give a positive value for each of 0..14")
        dominance[articulator] = values
    glides = doc.get("diphthong", {})
    if not isinstance(glides, dict) or not all(
            isinstance(v, list) and len(v) == 2 and all(isinstance(n, int) and 1 <= n <= 14 for n in v)
            for v in glides.values()):
        raise DataFileError(f"{where}: each diphthong maps to two visemes 1..14")
    closing = require(doc, "closing", list, where)
    if not all(isinstance(n, int) and 1 <= n <= 14 for n in closing):
        raise DataFileError(f"{where}: closing lists viseme numbers 1..14")
    spans = {}
    for key in ("closing_to_end", "voiceless_closing"):
        spans[key] = doc.get(key, [])
        if not isinstance(spans[key], list) or not all(isinstance(x, str) and x for x in spans[key]):
            raise DataFileError(f"{where}: {key} lists phoneme prefixes (strings)")
    jaw = require(doc, "jaw_faps", list, where)
    if not all(isinstance(n, int) and 3 <= n <= 68 for n in jaw):
        raise DataFileError(f"{where}: jaw_faps are low-level FAP numbers 3..68")
    try:
        ignore = re.compile(require(doc, "ignore_pattern", str, where))
    except re.error as exc:
        raise DataFileError(f"{where}: ignore_pattern: {exc}") from None
    return PhonemeTable(pause=frozenset(require(doc, "pause", list, where)),
                        transparent=frozenset(require(doc, "transparent", list, where)), ignore=ignore,
                        prefixes=tuple(sorted(prefixes.items(), key=lambda kv: -len(kv[0]))), dominance=dominance,
                        jaw_faps=tuple(jaw), closing=frozenset(closing),
                        closing_to_end=tuple(spans["closing_to_end"]),
                        voiceless_closing=tuple(spans["voiceless_closing"]),
                        diphthongs=tuple(sorted(((k, (v[0], v[1])) for k, v in glides.items()),
                                                key=lambda kv: -len(kv[0]))))


@lru_cache(maxsize=2)
def load_phoneme_table(path: str | None = None) -> PhonemeTable:
    source = Path(path) if path else generic_face_dir() / FILE_NAME
    return parse_phoneme_table(load_versioned_toml(source, FORMAT), file_label(source))
