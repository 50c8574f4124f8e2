"""The statistical feature-point model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from studio.base.errors import DataFileError, StudioError
from studio.population.pca import FDPModel, fit_fdp_model


def test_components_explain_the_required_variance(model):
    assert model.explained.sum() >= 0.98
    assert model.explained[:-1].sum() < 0.98  # the fewest that do
    assert np.all(np.diff(model.sigma) <= 0)
    np.testing.assert_allclose(model.components @ model.components.T, np.eye(model.n_components), atol=1e-10)


def test_zero_scores_give_the_mean_face(model, database):
    np.testing.assert_allclose(model.reconstruct(np.zeros(model.n_components)), model.mean)
    np.testing.assert_allclose(model.mean, database.fdps.mean(axis=0), atol=1e-9)
    assert model.mahalanobis(model.mean) == pytest.approx(0.0, abs=1e-9)


def test_round_trip(model, database, rng):
    b = rng.normal(size=(5, model.n_components)) * model.sigma
    np.testing.assert_allclose(model.project(model.reconstruct(b)), b, atol=1e-8)
    # database faces: reconstruction from the kept components is close
    x = database.fdps[:50]
    back = model.reconstruct(model.project(x))
    assert np.sqrt(((back - x) ** 2).sum(axis=-1).mean()) < 1.5
    np.testing.assert_allclose(model.residual(x), np.sqrt(((back - x) ** 2).sum(axis=-1).mean(axis=-1)))


def test_random_scores_stay_within_k_sigma(model):
    for k in (0.5, 1.0, 3.0):
        b = np.stack([model.random_scores(4, i, k) for i in range(300)])
        assert np.all(np.abs(b) <= k * model.sigma + 1e-9)
        assert np.abs(b / model.sigma).max() > 0.9 * k
    assert model.mahalanobis(model.random_fdps(4, 1, 0.5)[0]) <= 0.5 * np.sqrt(model.n_components) + 1e-9


def test_random_faces_depend_only_on_seed_and_index(model):
    a = model.random_fdps(9, 6, 3.0)
    b = model.random_fdps(9, 3, 3.0, start=3)
    np.testing.assert_array_equal(a[3:], b)
    assert not np.allclose(model.random_fdps(10, 1, 3.0), a[:1])


def test_mahalanobis_is_the_distance_in_sd_units(model):
    b = np.zeros(model.n_components)
    b[0], b[3] = 2 * model.sigma[0], -1 * model.sigma[3]
    assert model.mahalanobis(model.reconstruct(b)) == pytest.approx(np.sqrt(5))


@settings(max_examples=20, deadline=None)
@given(st.floats(-np.pi, np.pi), st.tuples(*[st.floats(-300, 300)] * 3))
def test_aligned_scores_do_not_depend_on_pose(model, database, yaw, shift):
    rot = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    x = database.fdps[3]
    moved = x @ rot.T + np.array(shift)
    assert model.mahalanobis(moved, align=True) == pytest.approx(model.mahalanobis(x, align=True), abs=1e-6)


def test_save_and_load(model, tmp_path):
    path = model.save(tmp_path / "m.npz")
    loaded = FDPModel.load(path)
    assert loaded.ids == model.ids and loaded.meta == model.meta
    for name in ("mean", "components", "sigma", "explained"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(model, name))


def test_load_rejects_bad_files(model, tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a model")
    with pytest.raises(DataFileError, match="not a Face Studio FDP model"):
        FDPModel.load(tmp_path / "junk.npz")
    with pytest.raises(DataFileError, match="not found"):
        FDPModel.load(tmp_path / "missing.npz")
    import json
    path = model.save(tmp_path / "m.npz")
    with np.load(path) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays["meta"]))
    meta["format_version"] = 9
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "v9.npz", **arrays)
    with pytest.raises(DataFileError, match="unknown model format_version 9"):
        FDPModel.load(tmp_path / "v9.npz")


def test_bad_input(model, database):
    with pytest.raises(StudioError, match="shape"):
        model.project(np.zeros((80, 3)))
    bad = database.fdps[0].copy()
    bad[5, 1] = np.nan
    with pytest.raises(StudioError, match="NaN"):
        model.mahalanobis(bad)
    with pytest.raises(StudioError, match="at least two"):
        fit_fdp_model(database.fdps[:1], database.fdp_ids)
