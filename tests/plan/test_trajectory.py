"""Eq. (10): the interpolated basis, time warping and derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.basis import FunctionalBasis
from pipeline.core.errors import DataError
from pipeline.plan.trajectory import BasisInterpolant, Trajectory


def test_interpolant_reproduces_the_grid(basis, interp) -> None:
    G = interp.evaluate(basis.t_norm)
    assert_allclose(G[:, 0], basis.mean_rad, atol=1e-12)
    assert_allclose(G[:, 1:], basis.components, atol=1e-12)


def test_trajectory_is_eq10_and_scales_with_duration(basis, interp, rng) -> None:
    q_bar = rng.normal(size=7)
    alpha = rng.normal(size=(7, 2))
    for T in (0.8, 2.5):
        tr = Trajectory(interp, q_bar, alpha, T)
        t = basis.t_norm * T  # grid times of the warped motion
        expected = q_bar[:, None] + basis.mean_rad + np.einsum("jk,jkn->jn", alpha, basis.components[:, :2])
        assert_allclose(tr.positions(t), expected.T, atol=1e-12)
    # Speeds and jerk match finite differences and pick up 1/T^k.
    tr1, tr2 = Trajectory(interp, q_bar, alpha, 1.0), Trajectory(interp, q_bar, alpha, 2.0)
    t = np.linspace(0.1, 0.9, 9)
    h = 1e-5
    fd = (tr1.positions(t + h) - tr1.positions(t - h)) / (2 * h)
    assert_allclose(tr1.speeds(t), fd, rtol=1e-6, atol=1e-6)
    assert_allclose(tr2.speeds(2 * t), tr1.speeds(t) / 2, atol=1e-10)
    assert_allclose(tr2.jerk(2 * t), tr1.jerk(t) / 8, atol=1e-8)
    fd3 = (tr1.derivative(t + h, 2) - tr1.derivative(t - h, 2)) / (2 * h)
    assert_allclose(tr1.jerk(t), fd3, rtol=1e-4, atol=1e-3)


def test_bad_grid_is_a_clear_error(basis) -> None:
    shifted = FunctionalBasis(basis.t_norm * 0.5, basis.mean_rad, basis.components, basis.explained_variance_ratio)
    with pytest.raises(DataError, match=r"span \[0, 1\]"):
        BasisInterpolant.from_basis(shifted)


def _rest_to_rest_basis() -> FunctionalBasis:
    """Components that start and end at the same value (like trials that return to rest)."""
    u = np.linspace(0.0, 1.0, 101)
    comps = np.stack([np.sqrt(2) * np.sin(np.pi * k * u) for k in (1, 2, 3)])  # unit L2 norm
    return FunctionalBasis(u, np.zeros((7, u.size)), np.broadcast_to(comps, (7, 3, u.size)).copy(), np.full((7, 3), 1 / 3))


def test_window_maps_the_motion_onto_part_of_the_basis_time() -> None:
    from pipeline.plan.free_motion import closed_form
    from pipeline.plan.trajectory import auto_window_end

    basis = _rest_to_rest_basis()
    assert auto_window_end(basis) == pytest.approx(0.5)
    full = BasisInterpolant.from_basis(basis)
    half = full.windowed((0.0, 0.5))
    u = np.linspace(0, 1, 11)
    assert_allclose(half.evaluate(u), full.evaluate(0.5 * u), atol=1e-12)
    assert_allclose(half.evaluate(u, 1), 0.5 * full.evaluate(0.5 * u, 1), atol=1e-9)
    q0, qf = np.zeros(7), np.linspace(-0.5, 0.8, 7)
    for interp, falls_back in ((full, True), (half, False)):
        e = interp.evaluate(np.array([0.0, 1.0]))
        fm = closed_form(q0, qf, e[:, :, 0], e[:, :, 1])
        assert fm.fallback.all() == falls_back and np.all(np.isfinite(fm.alpha))
    a, b = Trajectory(half, fm.q_bar, fm.alpha, 1.0).endpoints()
    assert_allclose(a, q0, atol=1e-9) and assert_allclose(b, qf, atol=1e-9)
    assert np.abs(fm.alpha).max() < 1.0  # |Delta| / sqrt(2): no blow-up
