"""A facial database's files: its table (CSV and Parquet), the measures'
summary (CSV and JSON) and their distributions (PNG)."""

from __future__ import annotations

import json
from pathlib import Path

from ..base.atomic import atomic_path
from ..population.database import FaceDatabase
from .png import save_png
from ..render.plots import measure_distributions


def write_database_files(db: FaceDatabase, out_dir: str | Path) -> list[Path]:
    """Write a facial database and its statistics into a folder.

    Files: ``database.csv``, ``database.parquet``, ``measure_summary.csv``,
    ``measure_summary.json``, ``measure_distributions.png``. Each file is
    written to a temporary name and renamed, so none is ever partial.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = pa.table(db.columns())
    meta = {"generator": "face-studio database", "seed": str(db.seed), "sigma": str(db.sigma),
            "units": "mm (feature points and mm-measures)",
            "axes": "+x subject's left, +y up, +z out of the face"}
    table = table.replace_schema_metadata(meta)
    written = []
    with atomic_path(out / "database.csv") as tmp:
        pacsv.write_csv(table, tmp)
    written.append(out / "database.csv")
    with atomic_path(out / "database.parquet") as tmp:
        pq.write_table(table, tmp)
    written.append(out / "database.parquet")
    summary = db.summary()
    with atomic_path(out / "measure_summary.json") as tmp:
        Path(tmp).write_text(json.dumps({"format_version": 1, "faces": len(db), "seed": db.seed,
                                         "sigma": db.sigma, "measures": summary}, indent=2) + "\n")
    written.append(out / "measure_summary.json")
    keys = list(summary[0])
    with atomic_path(out / "measure_summary.csv") as tmp:
        lines = [",".join(keys)] + [",".join(f"{r[k]:.4f}" if isinstance(r[k], float) else str(r[k]) for k in keys)
                                    for r in summary]
        Path(tmp).write_text("\n".join(lines) + "\n")
    written.append(out / "measure_summary.csv")
    with atomic_path(out / "measure_distributions.png") as tmp:
        save_png(measure_distributions(db), tmp)
    written.append(out / "measure_distributions.png")
    return written
