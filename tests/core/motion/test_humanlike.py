"""Human-likeness figures on profiles with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.motion.humanlike import (
    finite_difference_derivatives,
    human_likeness,
    jerk_figures,
    jerk_figures_batch,
    sparc,
    sparc_batch,
    speed_peak_counts,
)
from testkit.demo_basis import minimum_jerk


def _minjerk(T=1.5, n=400, amplitude=1.0):
    t = np.linspace(0, T, n)
    u = t / T
    v = amplitude / T * 30 * u**2 * (1 - u) ** 2
    j = amplitude / T**3 * (60 - 360 * u + 360 * u**2)
    return t, np.tile(v[:, None], (1, 7)), np.tile(j[:, None], (1, 7))


def test_minimum_jerk_profile_figures() -> None:
    t, v, j = _minjerk()
    hl = human_likeness(t, v, j)
    assert hl.speed_peaks == [1] * 7
    assert min(hl.min_jerk_r2) > 0.999 and hl.speed_min_jerk_r2 > 0.999
    # Dimensionless jerk of a minimum-jerk motion: 720 / 1.875^2 (independent of T and amplitude).
    assert hl.dimensionless_jerk == pytest.approx(720 / 1.875**2, rel=1e-3)
    assert -1.7 < hl.sparc < -1.3
    # Paper-style norm: mean |jerk| (rad/s^3) x (1 ms)^3, over the 7 joints.
    assert hl.jerk_norm_rad == pytest.approx(np.trapezoid(np.linalg.norm(j, axis=1), t) / 1.5 * 1e-9, rel=1e-9)


def test_two_bumps_and_jerkier_motion_score_worse() -> None:
    t = np.linspace(0, 2, 500)
    u = t / 2
    q = np.column_stack([minimum_jerk(np.clip(2 * u, 0, 1)) + minimum_jerk(np.clip(2 * u - 1, 0, 1))] * 7)
    v, j = finite_difference_derivatives(t, q)
    hl2 = human_likeness(t, v, j)
    assert hl2.speed_peaks == [2] * 7
    t1, v1, j1 = _minjerk(T=2, n=500, amplitude=2)
    hl1 = human_likeness(t1, v1, j1)
    assert hl2.sparc < hl1.sparc and hl2.log_dimensionless_jerk < hl1.log_dimensionless_jerk
    assert speed_peak_counts(np.zeros((10, 7))) == [0] * 7
    assert sparc(np.zeros(50), 100.0) == 0.0


def test_batched_figures_equal_one_profile_at_a_time() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.2, 121)
    u = t / 1.2
    wobble = np.sin(9 * u)[:, None]
    q = np.stack([np.outer(minimum_jerk(u), rng.normal(size=7)) + 0.02 * rng.normal(size=(1, 7)) * wobble
                  for _ in range(5)] + [np.zeros((121, 7))])  # the last one does not move
    v, j = finite_difference_derivatives(t, q)
    assert v.shape == j.shape == q.shape
    speed = np.linalg.norm(v, axis=-1)
    batch = jerk_figures_batch(t, speed, j)
    arcs = sparc_batch(speed, 100.0)
    for i in range(q.shape[0]):
        vi, ji = finite_difference_derivatives(t, q[i])
        np.testing.assert_array_equal(v[i], vi)
        np.testing.assert_array_equal(j[i], ji)
        one = jerk_figures(t, speed[i], ji)
        np.testing.assert_allclose([b[i] for b in batch], one, rtol=1e-13, equal_nan=True)
        assert arcs[i] == pytest.approx(sparc(speed[i], 100.0), rel=1e-13, abs=0.0)
    assert np.isnan(batch[2][-1]) and np.isnan(batch[3][-1]) and arcs[-1] == 0.0  # still: no dimensionless jerk
