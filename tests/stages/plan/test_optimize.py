"""Cost (17): gradients, the exact-endpoint variant and joint limits."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from pipeline.core.motion.trajectory import Trajectory
from pipeline.stages.plan.free_motion import closed_form
from pipeline.stages.plan.obstacles import ObstacleField
from pipeline.stages.plan.optimize import PlanProblem, extend, solve
from testkit.planner import GEOMETRY, LIMITS, SETTINGS, poses


def _problem(interp, task="T2", radius=50.0, limits=LIMITS, **kw):
    q0, qf = poses(task)
    e = interp.evaluate(np.array([0.0, 1.0]))
    free = closed_form(q0, qf, e[:, :, 0], e[:, :, 1], min_delta=0.01)
    tr = Trajectory(interp, free.q_bar, free.alpha, 1.5)
    from pipeline.core.arm.chain import forward_kinematics

    centre = forward_kinematics(tr.positions(np.array([0.75])), GEOMETRY).points_mm[0, 2]  # the wrist mid-motion
    field = ObstacleField(centre[None], np.array([radius]), form="penetration", kappa=10.0, softmin_mm=2.0)
    options = {"weight_reg": 0.0, "rest_weight": 0.0, "n_eval": 60, "n_limit": 60, "n_check": 200, **kw}
    return PlanProblem(interp, 1.5, q0, qf, field, GEOMETRY, rho=0.25, joint_limits=limits, **options), free


def test_cost_gradient_matches_finite_differences(interp, rng) -> None:
    pb, free = _problem(interp, weight_reg=1e-3, rest_weight=1e-3)
    x = extend(pb.initial_x(free, 1), 3) + rng.normal(size=28) * 0.05
    f, g = pb.cost(x)
    for _ in range(3):
        dx = rng.normal(size=x.size) * 1e-6
        fd = (pb.cost(x + dx, gradient=False)[0] - pb.cost(x - dx, gradient=False)[0]) / 2
        assert_allclose(g @ dx, fd, rtol=1e-4, atol=1e-15)


def test_exact_variant_m1_is_the_closed_form_and_m2_keeps_the_endpoints(interp) -> None:
    pb, free = _problem(interp)
    x1 = pb.initial_x(free, 1)
    r1 = solve(pb, x1, "exact", SETTINGS)
    assert_allclose(r1.x, x1, atol=1e-12)
    r2 = solve(pb, extend(r1.x, 2), "exact", SETTINGS)
    r0, rf = pb.endpoint_errors(r2.x)
    assert max(np.abs(r0).max(), np.abs(rf).max()) < 1e-9
    assert r2.cost < r1.cost  # the 7 new weights buy distance


def test_joint_limit_constraints_hold_on_the_samples(interp) -> None:
    tight = LIMITS.copy()
    pb, free = _problem(interp, limits=None)
    free_q = pb.samples(pb.initial_x(free, 1))
    tight[:, 0] = np.minimum(free_q.min(axis=0), LIMITS[:, 1]) - 0.02  # just room for the free motion
    tight[:, 1] = free_q.max(axis=0) + 0.02
    pb, free = _problem(interp, limits=tight)
    res = solve(pb, extend(pb.initial_x(free, 1), 2), "exact", SETTINGS)
    q = pb.samples(res.x)
    assert np.all(q >= tight[:, 0] - 1e-6) and np.all(q <= tight[:, 1] + 1e-6)
    unconstrained = _problem(interp, limits=None)[0]
    q_free = unconstrained.samples(solve(unconstrained, extend(pb.initial_x(free, 1), 2), "exact", SETTINGS).x)
    assert np.any(q_free < tight[:, 0] - 1e-3) or np.any(q_free > tight[:, 1] + 1e-3)  # the limits did bind


def test_rest_weight_brings_the_motion_to_rest_at_the_goal(interp) -> None:
    from pipeline.stages.plan.incremental import plan_incremental

    ends = []
    for w in (0.0, 1e-2):
        pb, free = _problem(interp, rest_weight=w)
        res = plan_incremental(pb, free, "exact", SETTINGS)
        ends.append(np.abs(pb.end_speed_u(res.x)).max())
        tr = Trajectory(interp, res.q_bar, res.alpha, 1.5)
        assert_allclose(tr.speeds(np.array([1.5]))[0] * 1.5, pb.end_speed_u(res.x), atol=1e-9)
    assert ends[1] < 0.2 * ends[0]
