"""CHOMP-style baseline: optimise the whole joint trajectory directly (for the benchmark).

The trajectory is ``n_waypoints`` (default 100) x 7 joint angles on evenly
spaced times over ``[0, t'_fin]``; the first and last waypoints are pinned to
the start and goal (so start/goal errors are zero by construction) and the
others are free: 98 x 7 = 686 variables. The cost is the smoothness term of
CHOMP (Ratliff et al. 2009; here squared finite-difference accelerations,
rad^2 per waypoint step) plus *the same* obstacle term as the fPC planner,
``rho P(q, P_O)`` of :class:`~pipeline.stages.plan.obstacles.ObstacleField`
evaluated on the waypoints:

.. math::

    J(Q) = \\sum_k \\|q_{k+1} - 2 q_k + q_{k-1}\\|^2 + \\rho P(Q, P_O),

minimised by scipy's L-BFGS-B with the joint ranges as bounds, from the same
initial guess as the planner (the closed-form free motion sampled at the
waypoints, which goes through the obstacles). CHOMP's covariant (Hessian-
preconditioned) gradient steps are replaced by L-BFGS-B, which builds its own
curvature model; this is the "scipy L-BFGS" direct trajectory optimisation
baseline the planner is compared against.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from pipeline.core.arm.geometry import N_JOINTS, ArmGeometry
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.obstacles import ObstacleField


@dataclass(frozen=True)
class BaselineResult:
    """Outcome of the direct trajectory optimisation."""

    time_s: FloatArray  # (n,)
    q: FloatArray  # (n, 7) waypoints, rad
    cost: float
    n_iterations: int
    n_evaluations: int
    success: bool
    message: str
    runtime_s: float


def smoothness(Q: FloatArray) -> tuple[float, FloatArray]:
    """Sum of squared second differences of the waypoints (rad^2) and its gradient (n, 7)."""
    acc = Q[2:] - 2.0 * Q[1:-1] + Q[:-2]
    g = np.zeros_like(Q)
    g[2:] += 2.0 * acc
    g[1:-1] -= 4.0 * acc
    g[:-2] += 2.0 * acc
    return float(np.sum(acc**2)), g


def chomp_baseline(
    q_init: FloatArray,
    obstacles: ObstacleField,
    geometry: ArmGeometry,
    *,
    duration_s: float,
    rho: float,
    joint_limits: FloatArray | None = None,
    max_iter: int = 2000,
    tol: float = 1e-10,
) -> BaselineResult:
    """Optimise the waypoints ``q_init`` (n, 7), first and last pinned (module docstring)."""
    start = time.perf_counter()
    q_init = np.asarray(q_init, dtype=float)
    n = q_init.shape[0]
    q0, qf = q_init[0], q_init[-1]
    ref = rho * float(np.sum(1.0 / obstacles.radii_mm**2)) if obstacles.n else 1.0
    n_ev = [0]

    def full(z):
        Q = np.empty((n, N_JOINTS))
        Q[0], Q[-1] = q0, qf
        Q[1:-1] = z.reshape(n - 2, N_JOINTS)
        return Q

    def fun(z):
        n_ev[0] += 1
        Q = full(z)
        s, gs = smoothness(Q)
        P, gP, _ = obstacles.potential(Q, geometry)
        g = gs + rho * gP
        return (s + rho * P) / ref, g[1:-1].ravel() / ref

    bounds = None
    if joint_limits is not None:
        lo = np.broadcast_to(joint_limits[:, 0], (n - 2, N_JOINTS)).ravel()
        hi = np.broadcast_to(joint_limits[:, 1], (n - 2, N_JOINTS)).ravel()
        bounds = list(zip(lo, hi, strict=True))
    z0 = q_init[1:-1].ravel()
    if bounds is not None:
        z0 = np.clip(z0, [b[0] for b in bounds], [b[1] for b in bounds])
    with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):  # as the planner
        warnings.simplefilter("ignore")
        res = minimize(fun, z0, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-9, "maxcor": 20})
    Q = full(res.x)
    return BaselineResult(
        time_s=np.linspace(0.0, duration_s, n),
        q=Q,
        cost=float(res.fun) * ref,
        n_iterations=int(res.nit),
        n_evaluations=n_ev[0],
        success=bool(res.success),
        message=str(res.message),
        runtime_s=time.perf_counter() - start,
    )
