"""The facial database drawn from the ICT identity space."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from studio.base.errors import StudioError
from studio.formats.database_files import write_database_files
from studio.population.database import build_database, identity_fdps
from studio.population.sampling import truncated_normal_batch


def test_default_database_is_large_and_truncated(database):
    assert len(database) >= 500
    assert np.abs(database.coefficients).max() <= database.sigma
    assert database.fdps.shape == (len(database), 84, 3)
    assert database.measures.shape == (len(database), len(database.measure_names))


def test_database_is_deterministic_and_independent_of_its_size():
    a = build_database(12, seed=5, sigma=3.0)
    b = build_database(20, seed=5, sigma=3.0)
    np.testing.assert_array_equal(a.coefficients, b.coefficients[:12])
    np.testing.assert_array_equal(a.fdps, b.fdps[:12])
    c = build_database(12, seed=6, sigma=3.0)
    assert not np.allclose(a.coefficients, c.coefficients)


def test_truncation_limit_is_respected():
    w = truncated_normal_batch(3, 0, 200, 100, 1.5)
    assert np.abs(w).max() <= 1.5 and np.abs(w).max() > 1.4
    assert abs(w.mean()) < 0.02


def test_population_varies_like_real_faces(database):
    stats = {row["measure"]: row for row in database.summary()}
    # adult anthropometry: mouth width ~ 50 mm, eye separation ~ 63 mm, nose width ~ 35 mm
    assert 40 < stats["mouth_width"]["mean"] < 60 and 2 < stats["mouth_width"]["sd"] < 8
    assert 55 < stats["eye_separation"]["mean"] < 72
    assert 28 < stats["nose_width"]["mean"] < 45
    for row in stats.values():
        assert row["min"] <= row["p5"] <= row["p50"] <= row["p95"] <= row["max"]


def test_fdps_follow_the_identity_weights(database):
    np.testing.assert_allclose(identity_fdps(database.coefficients[:3]), database.fdps[:3], atol=1e-9)


@pytest.mark.slow
def test_write_tables_statistics_and_plot(tmp_path):
    db = build_database(30, seed=1, sigma=3.0)
    files = write_database_files(db, tmp_path / "db")
    names = {p.name for p in files}
    assert names == {"database.csv", "database.parquet", "measure_summary.csv", "measure_summary.json",
                     "measure_distributions.png"}
    table = pq.read_table(tmp_path / "db" / "database.parquet")
    assert table.num_rows == 30
    np.testing.assert_allclose(table.column("mouth_width").to_numpy(), db.measures[:, db.measure_names.index("mouth_width")])
    assert "fdp_8.3_x" in table.column_names and "identity_099" in table.column_names
    header = (tmp_path / "db" / "database.csv").read_text().splitlines()[0]
    assert header.startswith('"face","seed","face_length"')
    summary = json.loads((tmp_path / "db" / "measure_summary.json").read_text())
    row = next(r for r in summary["measures"] if r["measure"] == "nose_length")
    x = db.measures[:, db.measure_names.index("nose_length")]
    assert row["mean"] == pytest.approx(x.mean()) and row["sd"] == pytest.approx(x.std(ddof=1))
    assert row["p95"] == pytest.approx(np.percentile(x, 95))
    assert not list((tmp_path / "db").glob(".*tmp*"))


@pytest.mark.parametrize("kwargs, message", [
    ({"count": 0}, "at least 1"), ({"count": 1}, "at least 2"), ({"count": 10 ** 9}, "more than"),
    ({"count": 10, "sigma": 0}, "positive"), ({"count": 10, "sigma": float("nan")}, "positive"),
    ({"count": 10, "seed": -3}, "non-negative"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(StudioError, match=message):
        build_database(**kwargs)
