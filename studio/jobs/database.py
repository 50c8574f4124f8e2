"""``face-studio database``: a facial database, its statistics, plot and PCA model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.checks import check_count, check_seed, check_sigma
from ..base.constants import DATABASE_SEED
from ..base.output import OutputFolder
from ..formats.database_files import write_database_files
from ..population.database import MAX_DATABASE_SIZE, build_database
from ..population.pca import fit_fdp_model


@dataclass(frozen=True)
class DatabaseRequest:
    """A database of ``count`` faces drawn with ``seed`` into the folder ``out``."""

    out: str | Path
    count: int = 500
    seed: int = DATABASE_SEED
    sigma: float = 3.0
    force: bool = False


@dataclass(frozen=True)
class DatabaseRun:
    """The files written."""

    count: int
    files: list[Path]


def run(request: DatabaseRequest) -> DatabaseRun:
    """Build a facial database and write its table, statistics, plot and PCA model
    into ``out`` as a whole (a new, empty or earlier ``database`` folder, or ``force``)."""
    r = request
    count = check_count(r.count, maximum=MAX_DATABASE_SIZE)
    seed, sigma = check_seed(r.seed), check_sigma(r.sigma)
    target = OutputFolder(r.out, "database", r.force)
    db = build_database(count, seed, sigma)
    with target.writing() as stage:
        files = write_database_files(db, stage)
        model = fit_fdp_model(db.fdps, db.fdp_ids, meta={"database_faces": len(db), "database_seed": db.seed,
                                                         "database_sigma": db.sigma})
        files.append(model.save(stage / "fdp_model.npz"))
    return DatabaseRun(count, [target.path / p.name for p in files])
