"""Identikit measures (``rules/measures.toml``): facial dimensions as formulas
over feature points, evaluated vectorised over a population."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path


from ..base.errors import DataFileError
from ..generic.feature_points import FeaturePointSet, load_feature_points
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, named_tables, require, table
from ..base.paths import rules_dir
from .formula import Formula, FormulaTable, parse_formula

FILE_NAME = "measures.toml"
_UNITS = ("mm", "ratio", "deg")
#: The kind of ``rules/measures.toml``.
FORMAT = DataFormat("face-studio-measures", 1, "the identikit measures", table(
    measure=entries("name", "label", "formula", "unit", "description")))


@dataclass(frozen=True)
class Measure:
    """One named measure."""

    name: str
    label: str
    unit: str
    description: str
    formula: Formula


@dataclass(frozen=True)
class MeasureSet(FormulaTable):
    """The measures of ``rules/measures.toml`` in file order."""

    measures: tuple[Measure, ...]

    @property
    def entries(self) -> tuple[Measure, ...]:
        return self.measures

    def __getitem__(self, name: str) -> Measure:
        for m in self.measures:
            if m.name == name:
                return m
        raise DataFileError(f"unknown measure {name!r}")


def parse_measures(doc: dict, fdps: FeaturePointSet, where: str = f"rules/{FILE_NAME}") -> MeasureSet:
    """Validate a parsed measures document."""
    out, seen = [], set()
    for label, name, entry in named_tables(doc, "measure", where):
        if not name.isidentifier():
            raise DataFileError(f"{label}: the name must be a snake_case identifier")
        if name in seen:
            raise DataFileError(f"{label}: defined twice")
        seen.add(name)
        unit = entry.get("unit", "mm")
        if unit not in _UNITS:
            raise DataFileError(f"{label}: unit must be one of {', '.join(_UNITS)}")
        formula = parse_formula(require(entry, "formula", str, label), fdps.index, label)
        out.append(Measure(name=name, label=str(entry.get("label", name)), unit=unit,
                           description=str(entry.get("description", "")), formula=formula))
    return MeasureSet(tuple(out))


@lru_cache(maxsize=4)
def load_measures(path: str | None = None) -> MeasureSet:
    """Load ``rules/measures.toml`` (or another file of the same format)."""
    source = Path(path) if path else rules_dir() / FILE_NAME
    return parse_measures(load_versioned_toml(source, FORMAT), load_feature_points(), file_label(source))
