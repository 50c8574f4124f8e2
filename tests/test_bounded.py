"""Warm-started bounded least squares against scipy's BVLS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from studio.animation import bounded
from studio.animation.bounded import bounded_lstsq

#: Agreement with a tightly converged BVLS (the minimiser is unique).
TOLERANCE = 1e-8


def _problem(rng, m=30, n=20):
    a = np.vstack([rng.normal(size=(m, n)), np.diag(rng.uniform(0.05, 0.5, n))])
    b = np.r_[rng.normal(size=m) * 3.0, np.zeros(n)]
    lo = -rng.uniform(0, 1, n) * (rng.random(n) < 0.5)
    hi = rng.uniform(0.1, 1, n)
    return a, b, lo, hi


def _reference(a, b, lo, hi):
    return lsq_linear(a, b, bounds=(lo, hi), method="bvls", tol=1e-14).x


def test_matches_bvls_cold_and_warm(rng):
    previous = None
    for _ in range(60):
        a, b, lo, hi = _problem(rng)
        cold = bounded_lstsq(a, b, lo, hi)
        # a start from an unrelated problem is only a hint
        warm = bounded_lstsq(a, b, lo, hi, previous)
        ref = _reference(a, b, lo, hi)
        assert np.abs(cold.x - ref).max() < TOLERANCE
        assert np.abs(warm.x - ref).max() < TOLERANCE
        assert np.all(cold.x >= lo) and np.all(cold.x <= hi)
        previous = cold


def test_kkt_conditions_hold(rng):
    a, b, lo, hi = _problem(rng, 40, 25)
    sol = bounded_lstsq(a, b, lo, hi)
    grad = a.T @ (a @ sol.x - b)
    free = ~(sol.at_lower | sol.at_upper)
    assert sol.at_lower.any() or sol.at_upper.any()  # the bounds matter in this problem
    assert np.abs(grad[free]).max() < 1e-8
    assert np.all(grad[sol.at_lower] >= -1e-8) and np.all(grad[sol.at_upper] <= 1e-8)


def test_warm_start_from_the_answer_takes_one_round(rng):
    a, b, lo, hi = _problem(rng)
    sol = bounded_lstsq(a, b, lo, hi)
    again = bounded_lstsq(a, b, lo, hi, sol)
    assert again.rounds == 1
    np.testing.assert_allclose(again.x, sol.x, atol=1e-12)


def test_falls_back_to_bvls_when_the_rounds_run_out(rng, monkeypatch):
    a, b, lo, hi = _problem(rng)
    monkeypatch.setattr(bounded, "MAX_ROUNDS", 0)
    sol = bounded_lstsq(a, b, lo, hi)
    assert sol.rounds == 0
    assert np.abs(sol.x - _reference(a, b, lo, hi)).max() < 1e-6


def test_unconstrained_answer_is_least_squares(rng):
    a, b, _, _ = _problem(rng)
    n = a.shape[1]
    sol = bounded_lstsq(a, b, np.full(n, -1e6), np.full(n, 1e6))
    np.testing.assert_allclose(sol.x, np.linalg.lstsq(a, b, rcond=None)[0], atol=1e-10)
    assert not sol.at_lower.any() and not sol.at_upper.any()


@pytest.mark.slow
def test_speech_frames_solve_as_with_bvls(studio):
    """The FAP animator's warm-started solves give scipy's answers on a speech track."""
    from studio.animation.faps import FapFrame

    face = studio.random_faces(1, seed=4, sigma=2.0)[0]
    faps = face.animator.faps
    calls = []
    original = bounded.bounded_lstsq

    def spy(a, b, lo, hi, start=None):
        sol = original(a, b, lo, hi, start)
        calls.append((a, b, lo, hi, sol))
        return sol

    import studio.animation.faps as fap_module

    mp = pytest.MonkeyPatch()
    mp.setattr(fap_module, "bounded_lstsq", spy)
    try:
        for k, amount in enumerate(np.linspace(0, 1, 8)):
            frame = FapFrame.neutral()
            frame.viseme = (1 + k % 14, 10, int(63 * amount))
            faps.state(frame)
    finally:
        mp.undo()
    assert len(calls) == 8
    for a, b, lo, hi, sol in calls:
        assert np.abs(sol.x - _reference(a, b, lo, hi)).max() < 1e-6
