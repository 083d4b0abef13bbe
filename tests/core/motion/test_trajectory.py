"""Eq. (10): the interpolated basis, time warping and derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.motion.trajectory import BasisInterpolant, Trajectory
from pipeline.core.vocabulary.errors import DataError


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
        BasisInterpolant.from_basis(shifted, warp="auto")


def _rest_to_rest_basis() -> FunctionalBasis:
    """Components that start and end at the same value (like trials that return to rest)."""
    u = np.linspace(0.0, 1.0, 101)
    comps = np.stack([np.sqrt(2) * np.sin(np.pi * k * u) for k in (1, 2, 3)])  # unit L2 norm
    return FunctionalBasis(u, np.zeros((7, u.size)), np.broadcast_to(comps, (7, 3, u.size)).copy(),
                           np.full((7, 3), 1 / 3))


def test_window_maps_the_motion_onto_part_of_the_basis_time() -> None:
    from pipeline.core.motion.trajectory import auto_window_end
    from pipeline.stages.plan.free_motion import closed_form

    basis = _rest_to_rest_basis()
    assert auto_window_end(basis) == pytest.approx(0.5)
    full = BasisInterpolant.from_basis(basis, warp="auto")
    half = full.windowed((0.0, 0.5), warp="linear")
    u = np.linspace(0, 1, 11)
    assert_allclose(half.evaluate(u), full.evaluate(0.5 * u), atol=1e-12)
    assert_allclose(half.evaluate(u, 1), 0.5 * full.evaluate(0.5 * u, 1), atol=1e-9)
    q0, qf = np.zeros(7), np.linspace(-0.5, 0.8, 7)
    for interp, falls_back in ((full, True), (half, False)):
        e = interp.evaluate(np.array([0.0, 1.0]))
        fm = closed_form(q0, qf, e[:, :, 0], e[:, :, 1], min_delta=0.01)
        assert fm.fallback.all() == falls_back and np.all(np.isfinite(fm.alpha))
    a, b = Trajectory(half, fm.q_bar, fm.alpha, 1.0).endpoints()
    assert_allclose(a, q0, atol=1e-9) and assert_allclose(b, qf, atol=1e-9)
    assert np.abs(fm.alpha).max() < 1.0  # |Delta| / sqrt(2): no blow-up


# -- reach window and minimum-jerk time warp ---------------------------------------------------

def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


def _reach_hold_return_basis() -> FunctionalBasis:
    """Like a daily-living trial: idle until u = 0.1, reach to 0.4, manipulate, return over [0.65, 0.95].

    The manipulation (a wiggle of S_0 and S_1 over [0.36, 0.62], starting
    before the reach has ended) means the basis never comes to rest between
    reach and return; its first near-stationary point is near u = 0.4.
    """
    u = np.linspace(0.0, 1.0, 201)
    reach = _smoothstep((u - 0.1) / 0.3) - _smoothstep((u - 0.65) / 0.3)  # 0 -> 1 -> 0
    wiggle = np.where((u > 0.36) & (u < 0.62), np.sin(np.pi * (u - 0.36) / 0.13) ** 4, 0.0)
    scale = np.linspace(0.6, 1.4, 7)[:, None]
    mean = 0.3 * scale * (reach + 0.1 * wiggle)
    c1 = scale * (reach + 0.2 * wiggle)
    c2 = np.sqrt(2) * np.sin(2 * np.pi * u)[None, :] * np.ones((7, 1))
    comps = np.stack([c1, c2], axis=1)  # (7, 2, n)
    return FunctionalBasis(u, mean, comps, np.full((7, 2), 0.5))


def test_minjerk_warp_keeps_the_window_ends_and_starts_and_ends_at_rest(basis, rng) -> None:
    from pipeline.core.motion.trajectory import minimum_jerk_scaling

    lin = BasisInterpolant.from_basis(basis, (0.2, 0.7), warp="linear")
    warped = BasisInterpolant.from_basis(basis, (0.2, 0.7), warp="auto")  # auto: cropped window -> minjerk
    assert warped.warp == "minjerk" and BasisInterpolant.from_basis(basis, warp="auto").warp == "linear"
    ends = np.array([0.0, 1.0])
    assert_allclose(warped.evaluate(ends), lin.evaluate(ends), atol=1e-12)  # eq. (13)-(16) unchanged
    for order in (1, 2):
        assert_allclose(warped.evaluate(ends, order), 0.0, atol=1e-12)
    # The same path, retimed: q_warped(u) = q_linear(h(u)).
    u = np.linspace(0.0, 1.0, 23)
    assert_allclose(warped.evaluate(u), lin.evaluate(minimum_jerk_scaling(u)), atol=1e-12)
    # Derivatives (Faa di Bruno) against central differences of the order below.
    tr = Trajectory(warped, rng.normal(size=7), rng.normal(size=(7, 2)), 1.3)
    t = np.linspace(0.05, 1.25, 13)
    h = 1e-5
    for order in (1, 2, 3):
        fd = (tr.derivative(t + h, order - 1) - tr.derivative(t - h, order - 1)) / (2 * h)
        assert_allclose(tr.derivative(t, order), fd, rtol=1e-5, atol=1e-4 * 10**order)
    with pytest.raises(ValueError, match="order 0-3"):
        warped.evaluate(u, 4)
    with pytest.raises(ValueError, match="time warp"):
        BasisInterpolant.from_basis(basis, (0.2, 0.7), warp="cubic")


def test_reach_window_starts_after_the_idle_phase_and_ends_at_a_speed_minimum() -> None:
    from pipeline.core.motion.trajectory import basis_speed_measure, reach_window

    basis = _reach_hold_return_basis()
    u = np.linspace(0.0, 1.0, 1001)
    m = basis_speed_measure(basis, u)
    for warp in ("linear", "minjerk"):
        a, b = reach_window(basis, warp=warp)
        ib = int(round(b * 1000))
        assert 0.1 < a < 0.25  # after the idle phase, before the reach's speed peak (u = 0.25)
        assert 0.36 <= b < 0.42  # the end of the reach, where the manipulation takes over
        assert m[ib] <= m[ib - 5 : ib + 6].min() + 1e-12  # a local minimum of the speed measure
        assert m[ib] < 0.5 * m.max()
    a_lin, _ = reach_window(basis, warp="linear")
    a_mj, b_mj = reach_window(basis, warp="minjerk")
    assert a_lin < a_mj  # the linear map starts at the onset, the warp where the basis is as fast as at b
    assert m[int(round(a_mj * 1000))] == pytest.approx(m[int(round(b_mj * 1000))], rel=0.05)
    assert m[int(round(a_lin * 1000))] <= 0.06 * m[:400].max()


def test_reach_window_keeps_the_full_window_of_a_point_to_point_basis(basis) -> None:
    from pipeline.core.motion.trajectory import reach_window, resolve_window

    assert reach_window(basis) == (0.0, 1.0)  # the demo basis is point-to-point: the paper's model
    assert resolve_window("reach", basis, "auto") == (0.0, 1.0)
    assert resolve_window("reach", None, "auto") == (0.0, 1.0)  # start-up check without the basis


def test_reach_window_free_motion_is_one_bell_per_joint_at_rest_at_both_ends() -> None:
    from pipeline.core.motion.humanlike import human_likeness
    from pipeline.core.motion.trajectory import resolve_window
    from pipeline.stages.plan.free_motion import closed_form

    basis = _reach_hold_return_basis()
    q0, qf = np.zeros(7), np.linspace(-0.6, 0.9, 7)
    t = np.linspace(0.0, 1.5, 301)
    figures = {}
    for name, window, warp in (("auto", (0.0, 0.6), "linear"),
                               ("reach", resolve_window("reach", basis, "auto"), "auto")):
        interp = BasisInterpolant.from_basis(basis, window, warp=warp)
        e = interp.evaluate(np.array([0.0, 1.0]))
        fm = closed_form(q0, qf, e[:, :, 0], e[:, :, 1], min_delta=0.01)
        tr = Trajectory(interp, fm.q_bar, fm.alpha, 1.5)
        assert_allclose(tr.endpoints(), (q0, qf), atol=1e-12)
        v = tr.speeds(t)
        figures[name] = (human_likeness(t, v, tr.jerk(t)), np.abs(v[[0, -1]]).max())
    hl, end_speed = figures["reach"]
    assert hl.speed_peaks == [1] * 7 and end_speed < 1e-9
    hl_old, end_old = figures["auto"]
    assert max(hl_old.speed_peaks) > 1 and end_old > 0.1  # the cut inside the manipulation
