"""The built-model cache (studio/base/cache.py): the same arrays with and without
it, damaged files rebuilt with one warning, two builders at once leave one valid
artifact, an unwritable folder builds in memory."""

from __future__ import annotations

import hashlib
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from studio import cli
from studio.base import cache
from studio.population import database as database_module
from studio.population.database import build_database, cached_database, database_artifact_key
from studio.population.pca import cached_fdp_model, fit_fdp_model

COUNT = 40  # a small database: the same code as the default one, quick to build
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty cache folder of this test, and the cache's messages."""
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    said: list[str] = []
    monkeypatch.setattr(cache, "_reporter", said.append)
    monkeypatch.setattr(cache, "_warned", set())
    return tmp_path / "cache", said


def _artifact(folder: Path, name: str) -> Path:
    (path,) = sorted(folder.glob(f"{name}-*.npz"))
    return path


def test_a_cached_database_is_the_built_one(folder):
    where, said = folder
    built = build_database(COUNT)
    first = cached_database(COUNT)  # built and stored
    built_db = [s for s in said if "facial database" in s]
    assert len(built_db) == 1 and built_db[0].startswith(f"building the facial database ({COUNT} faces) once")
    said.clear()
    again = cached_database(COUNT)  # read
    assert said == []
    for db in (first, again):
        assert db.coefficients.tobytes() == built.coefficients.tobytes()
        assert db.fdps.tobytes() == built.fdps.tobytes()
        assert db.measures.tobytes() == built.measures.tobytes()
        assert (db.seed, db.sigma, db.fdp_ids) == (built.seed, built.sigma, built.fdp_ids)
    assert _artifact(where, "database").name == f"database-{database_artifact_key(COUNT)[:24]}.npz"
    # other arguments are another artifact
    assert database_artifact_key(COUNT) != database_artifact_key(COUNT + 1)
    assert database_artifact_key(COUNT) != database_artifact_key(COUNT, seed=1)


def test_a_cached_model_is_the_fitted_one(folder):
    db = build_database(COUNT)
    meta = {"database_faces": COUNT, "database_seed": db.seed, "database_sigma": db.sigma}
    fitted = fit_fdp_model(db.fdps, db.fdp_ids, meta=dict(meta))
    for _ in range(2):  # built, then read
        m = cached_fdp_model(db.fdps, db.fdp_ids, dict(meta), database_artifact_key(COUNT))
        for k in ("mean", "components", "sigma", "explained"):
            assert getattr(m, k).tobytes() == getattr(fitted, k).tobytes()
        assert list(m.meta.items()) == list(fitted.meta.items()) and m.ids == fitted.ids


def test_a_cached_calibrator_calibrates_as_a_computed_one(folder, calibrator, random_sets):
    """The calibrator's precomputed solves read from the cache give the same vertices,
    bit for bit, as those computed in memory (every pass: reliable points, rigid pose)."""
    from studio.calibration.calibrate import Calibrator, cached_calibrator

    where, said = folder
    computed = Calibrator(calibrator.mesh, calibrator.fdps)
    built, read = cached_calibrator(), cached_calibrator()
    assert sum("calibration's precomputed solves" in s for s in said) == 1 and _artifact(where, "calibrator")
    for target in random_sets[:3]:
        for options in ({}, {"reliable_only": True}, {"pose": "rigid"}):
            want = computed.calibrate(target, **options).vertices
            for c in (built, read):
                assert c.calibrate(target, **options).vertices.tobytes() == want.tobytes()


def test_cached_scan_weights_are_the_measured_ones(folder):
    import dataclasses

    from studio.animation import rig

    where, said = folder
    measured = rig._measure_scan_weights()
    rig.scan_weights.cache_clear()
    try:
        for _ in range(2):  # built and stored, then read
            got = rig.scan_weights()
            rig.scan_weights.cache_clear()
            for f in dataclasses.fields(measured):
                want, have = getattr(measured, f.name), getattr(got, f.name)
                assert type(have) is type(want) and np.asarray(have).tobytes() == np.asarray(want).tobytes(), f.name
        assert sum("jaw and eyelid weights" in s for s in said) == 1 and _artifact(where, "scan-weights")
    finally:
        rig.scan_weights.cache_clear()


def _rewrite(path: Path, change) -> None:
    """Rewrite an artifact's zip with ``change(name, bytes) -> bytes`` applied to its members."""
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, data in members.items():
            z.writestr(n, change(n, data))
    path.write_bytes(buf.getvalue())


def _flip_an_array(name, data):
    if name == "fdps.npy":
        return data[:-8] + bytes(8)  # the last value changed, the file still a valid .npy
    return data


def _future_version(name, data):
    if name == "__meta__.npy":
        meta = json.loads(bytes(np.load(io.BytesIO(data))).decode())
        meta["format_version"] = 99
        out = io.BytesIO()
        np.save(out, np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        return out.getvalue()
    return data


@pytest.mark.parametrize("damage, why", [
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "unreadable"),
    (lambda p: _rewrite(p, _flip_an_array), "does not match its checksum"),
    (lambda p: _rewrite(p, _future_version), "version 99"),
    (lambda p: p.write_bytes(b""), "unreadable"),
], ids=["truncated", "wrong-hash", "wrong-version", "empty"])
def test_a_damaged_artifact_is_rebuilt_with_one_warning(folder, damage, why):
    where, said = folder
    good = cached_database(COUNT)
    path = _artifact(where, "database")
    damage(path)
    said.clear()
    again = cached_database(COUNT)
    warnings = [s for s in said if s.startswith("warning:")]
    assert len(warnings) == 1 and "is damaged" in warnings[0] and why in warnings[0], said
    assert again.fdps.tobytes() == good.fdps.tobytes()
    said.clear()
    cached_database(COUNT)  # the rebuilt file is good again
    assert said == [] and [f.valid for f in cache.cached_files(where)] == [True]


BUILD_IN_A_PROCESS = ("import hashlib, sys; from studio.population.database import cached_database; "
                      "print(hashlib.sha256(cached_database(int(sys.argv[1])).fdps.tobytes()).hexdigest())")


def test_two_processes_building_at_once_leave_one_valid_artifact(tmp_path):
    """Two fresh interpreters want the same database at once: one builds it, the
    other waits on the lock and reads it; one valid file is left, no temporaries."""
    env = dict(os.environ, **{cache.CACHE_ENV: str(tmp_path)})
    procs = [subprocess.Popen([sys.executable, "-c", BUILD_IN_A_PROCESS, str(COUNT)], env=env, cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-2000:] for _, err in outs]
    digests = [out.strip().splitlines()[-1] for out, _ in outs]
    assert digests[0] == digests[1] == hashlib.sha256(build_database(COUNT).fdps.tobytes()).hexdigest()
    assert sum("building the facial database" in err for _, err in outs) <= 1  # built once (no reporter: logged)
    files = cache.cached_files(tmp_path)
    assert sorted((f.name, f.valid) for f in files) == [("database", True), ("generic-mesh", True)]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".face-studio-tmp-")]


def test_an_unwritable_cache_folder_builds_in_memory_with_one_warning(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "cache"))
    said: list[str] = []
    monkeypatch.setattr(cache, "_reporter", said.append)
    monkeypatch.setattr(cache, "_warned", set())
    first = cached_database(COUNT)
    second = cached_database(COUNT + 1)
    warnings = [s for s in said if s.startswith("warning:")]
    assert len(warnings) == 1 and "cannot be written" in warnings[0] and "built in memory" in warnings[0]
    assert first.fdps.tobytes() == build_database(COUNT).fdps.tobytes() and len(second) == COUNT + 1


def test_cache_info_and_clear_touch_only_the_studios_files(folder, capsys):
    where, _ = folder
    cached_database(COUNT)
    (where / "notes.txt").write_text("mine")
    assert cli.main(["cache", "--info"]) == 0
    out = capsys.readouterr().out
    assert f"cache folder: {where}" in out and "database" in out and " ok " in out and "1 artifact(s)" in out
    assert cli.main(["cache", "--clear"]) == 0
    assert "removed 2 file(s)" in capsys.readouterr().out  # the artifact and its lock
    assert sorted(p.name for p in where.iterdir()) == ["notes.txt"]
    assert cli.main(["--cache", str(where / "other"), "cache"]) == 0
    assert "(not made yet)" in capsys.readouterr().out


@pytest.mark.render
def test_a_command_writes_the_same_bytes_with_and_without_the_cache(tmp_path, monkeypatch, capsys):
    """A fresh studio (nothing in memory) with an empty cache (it builds the models),
    a warm one (it reads them), one rebuilt after ``cache --clear``, and none at
    all (an unwritable folder: built in memory)."""
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    folders = [tmp_path / "cache"] * 3 + [blocker / "cache"]
    runs = []
    for k, folder in enumerate(folders):
        monkeypatch.setenv(cache.CACHE_ENV, str(folder))
        monkeypatch.setattr(database_module, "_cache", {})
        if k == 2:
            assert cli.main(["cache", "--clear"]) == 0
        out = tmp_path / f"r{k}"
        assert cli.main(["random", "--count", "2", "--seed", "9", "--size", "64", "--formats", "fdp,glb,png",
                         "--out", str(out)]) == 0
        runs.append({p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
                     if p.is_file() and p.name != ".face-studio-output.json"})
    err = capsys.readouterr().err
    assert err.count("building the facial database") == 3  # empty, after --clear, and in memory
    assert err.count("cannot be written") == 1
    assert runs[0] == runs[1] == runs[2] == runs[3]


def test_an_artifact_reads_back_as_numpy_reads_it(tmp_path):
    """The cache's own reader (straight from the file into new arrays) gives what
    numpy's gives, for every layout an artifact may hold; a compressed file is
    left to numpy's reader; the arrays are writeable copies, as numpy's are."""
    rng = np.random.default_rng(3)
    arrays = {"floats": rng.normal(size=(7, 5)),
              "fortran": np.asfortranarray(rng.normal(size=(4, 6)).astype(np.float32)),
              "ints": rng.integers(-9, 9, size=(3, 2, 2)), "bytes": rng.integers(0, 255, 11).astype(np.uint8),
              "empty": np.zeros((0, 3)), "scalar": np.array(2.5), "big_endian": np.arange(6, dtype=">i4"),
              "flags": rng.random(9) > 0.5}
    path = tmp_path / "a.npz"
    path.write_bytes(cache._encode("test", "k", arrays))
    got = cache._read_members(path)
    with np.load(path) as z:
        want = {k: z[k] for k in z.files}
    assert set(got) == set(want) == set(arrays) | {cache._META}
    for k, a in want.items():
        assert got[k].dtype == a.dtype and got[k].shape == a.shape and np.array_equal(got[k], a), k
        assert got[k].flags.writeable, k
    assert cache._decode(path, "test", "k").keys() == arrays.keys()
    compressed = tmp_path / "c.npz"
    np.savez_compressed(compressed, x=np.ones(3))
    assert cache._read_members(compressed) is None
