"""Algorithm 1 on an obstacle placed on the free-motion path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.stages.plan.incremental import plan_incremental
from pipeline.stages.plan.obstacles import ObstacleField, min_distances
from testkit.planner import SETTINGS
from tests.stages.plan.test_optimize import _problem


@pytest.mark.parametrize("variant", ["exact", "penalty"])
def test_blocked_free_motion_enrols_a_second_component_and_clears(interp, variant) -> None:
    pb, free = _problem(interp)
    assert min_distances(pb.samples(pb.initial_x(free, 1)), pb.geometry, pb.obstacles.centres_mm)[0] < 10.0  # hit
    res = plan_incremental(pb, free, variant, SETTINGS)
    assert res.M >= 2
    d = min_distances(pb.samples(res.x), pb.geometry, pb.obstacles.centres_mm)
    assert d[0] > pb.obstacles.radii_mm[0]
    r0, r1 = pb.endpoint_errors(res.x)
    assert max(np.abs(r0).max(), np.abs(r1).max()) < 1e-3
    assert len(res.cost_by_M) >= 2 and res.cost_by_M[1] < res.cost_by_M[0]
    assert 0.0 < res.first_share <= 1.0 + 1e-12


def test_no_obstacle_is_the_closed_form_with_one_component(interp) -> None:
    pb, free = _problem(interp)
    none = ObstacleField(np.zeros((0, 3)), np.zeros(0), form="penetration", kappa=10.0, softmin_mm=2.0)
    empty = replace(pb, obstacles=none, rho=1.0, joint_limits=None)
    res = plan_incremental(empty, free, "penalty", SETTINGS)
    assert res.M == 1 and res.cost_by_M[0] < 1e-20 and "closed form" in res.stop_reason


def test_literal_eq19_cannot_leave_a_penetrated_sphere(interp) -> None:
    """The documented flaw of eq. (19) as printed: no gradient inside, so nothing moves."""
    pb, free = _problem(interp)
    lit = ObstacleField(pb.obstacles.centres_mm, pb.obstacles.radii_mm, form="literal", kappa=10.0, softmin_mm=0.0)
    pb_lit = replace(pb, obstacles=lit)
    res = plan_incremental(pb_lit, free, "exact", replace(SETTINGS, smax=3))
    d = min_distances(pb_lit.samples(res.x), pb.geometry, lit.centres_mm)
    assert d[0] < lit.radii_mm[0]


def test_multistart_never_worsens_the_local_solution(interp) -> None:
    from pipeline.stages.plan.incremental import global_search

    pb, free = _problem(interp)
    res = plan_incremental(pb, free, "exact", replace(SETTINGS, smax=3))
    local = res.cost_by_M[res.M - 1]
    res = global_search(pb, res, "exact", replace(SETTINGS, global_starts=3), seed=1)
    assert res.cost_global <= local and np.isfinite(res.runtime_global_s)
    assert pb.cost(res.x, gradient=False)[0] == pytest.approx(res.cost_global)


def test_min_duration_is_the_retiming_that_meets_the_speed_limit(interp) -> None:
    from pipeline.core.motion.trajectory import Trajectory
    from pipeline.stages.plan.experiment import min_duration

    pb, free = _problem(interp)
    tr = Trajectory(interp, free.q_bar, free.alpha, 1.5)
    t = np.linspace(0, 1.5, 400)
    T = min_duration(tr, t, max_speed=2.0, max_acc=1e9)  # speed-bound
    fast = Trajectory(interp, free.q_bar, free.alpha, T)
    assert np.abs(fast.speeds(np.linspace(0, T, 400))).max() == pytest.approx(2.0, rel=1e-9)
