"""Fixtures of the evaluation tests: the planner's stand-in basis, random training scores and segments."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.motion.trajectory import BasisInterpolant
from testkit.demo_basis import demo_basis

Q0 = np.array([-0.31, -0.58, -0.8, 0.47, -1.23, 0.22, 0.65])  # paper Table 1, T1
Q1 = np.array([-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15])


@pytest.fixture(scope="session")
def basis():
    return demo_basis(s_max=4)


@pytest.fixture(scope="session")
def basis_values(basis):
    """``S_0..S_smax`` on basis time: the plan stage's quintic interpolant, linear map, full window."""
    return BasisInterpolant.from_basis(basis, warp="linear").evaluate


@pytest.fixture(scope="session")
def scores():
    """Correlated random training scores: q_bar (300, 7) rad, alpha (300, 7, 4)."""
    rng = np.random.default_rng(1)
    n, d = 300, 7 * 5
    mix = rng.normal(size=(d, d)) * 0.1 + np.diag(rng.uniform(0.1, 0.5, d))
    z = rng.normal(size=(n, d)) @ mix.T + rng.normal(0.0, 0.3, d)
    z = z.reshape(n, 7, 5)
    return z[:, :, 0], z[:, :, 1:]


def _segment(rng, n=None):
    """A minimum-jerk move between random poses with a smooth bump: (time_s (n,), q (n, 7))."""
    n = n or int(rng.integers(80, 140))
    t = np.linspace(0.0, rng.uniform(0.8, 1.5), n)
    u = t / t[-1]
    h = u**3 * (10 - 15 * u + 6 * u**2)
    a = Q0 + rng.normal(0.0, 0.1, 7)
    b = Q1 + rng.normal(0.0, 0.1, 7)
    bump = np.outer(np.sin(np.pi * u), rng.normal(0.0, 0.05, 7))
    return t, a + np.outer(h, b - a) + bump


@pytest.fixture(scope="session")
def segments():
    rng = np.random.default_rng(2)
    return [_segment(rng) for _ in range(30)]
