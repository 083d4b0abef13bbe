"""Eq. (13-16): the closed form, its S_0(0) term and the near-zero fallback."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.motion.trajectory import BasisInterpolant, Trajectory
from pipeline.stages.plan.free_motion import closed_form
from testkit.planner import POSES, poses


def _ends(interp):
    e = interp.evaluate(np.array([0.0, 1.0]))
    return e[:, :, 0], e[:, :, 1]


@pytest.mark.parametrize("task", sorted(POSES))
def test_start_and_goal_to_1e9(interp, task) -> None:
    q0, qf = poses(task)
    e0, e1 = _ends(interp)
    fm = closed_form(q0, qf, e0, e1, min_delta=0.01)
    assert not fm.fallback.any() and fm.alpha.shape == (7, 1)
    a, b = Trajectory(interp, fm.q_bar, fm.alpha, 1.7).endpoints()
    assert np.abs(a - q0).max() < 1e-9 and np.abs(b - qf).max() < 1e-9
    # Eq. (16) as printed (without S_0(0)) misses the start by S_0(0).
    printed = q0 - fm.alpha[:, 0] * e0[:, 1]
    assert_allclose(printed - fm.q_bar, e0[:, 0], atol=1e-12)
    assert np.abs(e0[:, 0]).max() > 1e-3


def _degenerate(basis, joint, all_components=False):
    """A basis whose component 1 (or every component) has S(1) = S(0) for one joint."""
    comps = basis.components.copy()
    u = basis.t_norm
    ks = range(comps.shape[1]) if all_components else [0]
    for k in ks:
        c = comps[joint, k]
        comps[joint, k] = c - (c[-1] - c[0]) * u  # remove the endpoint difference
    return FunctionalBasis(u, basis.mean_rad, comps, basis.explained_variance_ratio)


def test_near_zero_denominator_falls_back_to_another_component(basis) -> None:
    interp = BasisInterpolant.from_basis(_degenerate(basis, joint=3), warp="auto")
    q0, qf = poses("T4")
    e0, e1 = _ends(interp)
    fm = closed_form(q0, qf, e0, e1, min_delta=0.01)
    assert fm.fallback_joints == [4]
    assert fm.component[3] > 1 and fm.exact.all()
    assert np.all(np.isfinite(fm.alpha)) and np.all(np.isfinite(fm.q_bar))
    a, b = Trajectory(interp, fm.q_bar, fm.alpha, 1.0).endpoints()
    assert np.abs(a - q0).max() < 1e-9 and np.abs(b - qf).max() < 1e-9


def test_no_usable_component_gives_a_bounded_inexact_solution(basis) -> None:
    interp = BasisInterpolant.from_basis(_degenerate(basis, joint=0, all_components=True), warp="auto")
    q0, qf = poses("T3")
    e0, e1 = _ends(interp)
    fm = closed_form(q0, qf, e0, e1, min_delta=0.01)
    assert fm.fallback_joints == [1] and fm.component[0] == 0 and not fm.exact[0]
    bound = abs(qf[0] - q0[0] - (e1[0, 0] - e0[0, 0])) / (2 * 0.01)
    assert np.all(np.abs(fm.alpha[0]) <= bound + 1e-9)
    a, b = Trajectory(interp, fm.q_bar, fm.alpha, 1.0).endpoints()
    assert abs(a[0] - q0[0]) < 1e-9  # the start is still exact through q_bar
    assert np.abs(b[1:] - qf[1:]).max() < 1e-9  # the other joints are unaffected
