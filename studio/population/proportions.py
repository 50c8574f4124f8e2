"""Facial proportions (``rules/proportions.toml``): ratios of the measures,
evaluated vectorised over faces, and a face's proportions vector in
population SD units (after Mena-Chalco et al., section IV)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..base.errors import DataFileError, StudioError
from ..generic.feature_points import load_feature_points
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, named_tables, require, table
from ..base.paths import rules_dir
from .formula import Formula, FormulaTable, parse_formula
from .measures import MeasureSet, load_measures

FILE_NAME = "proportions.toml"
MIN_PROPORTIONS = 15
#: The kind of ``rules/proportions.toml``.
FORMAT = DataFormat("face-studio-proportions", 1, "the facial proportions", table(
    proportion=entries("name", "label", "formula")))


@dataclass(frozen=True)
class Proportion:
    name: str
    label: str
    formula: Formula


@dataclass(frozen=True)
class ProportionSet(FormulaTable):
    """The proportions of ``rules/proportions.toml`` in file order."""

    proportions: tuple[Proportion, ...]

    @property
    def entries(self) -> tuple[Proportion, ...]:
        return self.proportions

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(p.label for p in self.proportions)

    def index(self, name: str) -> int:
        """Position of a proportion by name (a clear error for unknown names)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise StudioError(f"unknown proportion {name!r}; known: {', '.join(self.names)}") from None


def parse_proportions(doc: dict, measures: MeasureSet, where: str = f"rules/{FILE_NAME}") -> ProportionSet:
    """Validate a parsed proportions document against the measures."""
    names = {m.name: m.formula.evaluate for m in measures.measures}
    fdps = load_feature_points()
    out, seen = [], set()
    for label, name, entry in named_tables(doc, "proportion", where):
        if not name.isidentifier() or name in seen or name in names:
            raise DataFileError(f"{label}: the name must be a new snake_case identifier")
        seen.add(name)
        formula = parse_formula(require(entry, "formula", str, label), fdps.index, label, names=names)
        out.append(Proportion(name, str(entry.get("label", name)), formula))
    if len(out) < MIN_PROPORTIONS:
        raise DataFileError(f"{where}: {len(out)} proportions; the caricature needs at least {MIN_PROPORTIONS}")
    return ProportionSet(tuple(out))


@lru_cache(maxsize=4)
def load_proportions(path: str | None = None) -> ProportionSet:
    """Load ``rules/proportions.toml`` (or another file of the same format)."""
    source = Path(path) if path else rules_dir() / FILE_NAME
    return parse_proportions(load_versioned_toml(source, FORMAT), load_measures(), file_label(source))


@dataclass(frozen=True)
class ProportionStats:
    """The population's proportions: mean and SD per proportion.

    Attributes
    ----------
    proportions : ProportionSet
    mean, sd : (P,) float
    population : (n, P) float
        Every database face's proportions (for nearest-face checks).
    """

    proportions: ProportionSet
    mean: np.ndarray
    sd: np.ndarray
    population: np.ndarray

    @classmethod
    def of(cls, proportions: ProportionSet, fdps: np.ndarray) -> "ProportionStats":
        """From a population's (n, 84, 3) FDP sets."""
        values = proportions.evaluate(fdps)
        sd = values.std(axis=0)
        if (sd <= 0).any():
            raise DataFileError("a proportion does not vary over the population: "
                                + ", ".join(np.array(proportions.names)[sd <= 0]))
        return cls(proportions, values.mean(axis=0), sd, values)

    def z(self, points: np.ndarray) -> np.ndarray:
        """The proportions vector in population SD units: (84, 3) -> (P,), (n, 84, 3) -> (n, P)."""
        return (self.proportions.evaluate(points) - self.mean) / self.sd
