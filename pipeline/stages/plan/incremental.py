"""Algorithm 1: enrol fPCs one at a time until the cost stops improving.

The paper's Algorithm 1 starts from the closed form (eq. 15-16), solves (17)
for ``M = 1``, then ``M = 2, ...`` warm-starting each solve from the previous
optimum (new weights zero), and stops at line 14 when
``r_i - r_{i-1} <= R_tol`` or ``M = s_max``. As printed that test is always
true after the first solve (``r_0 = inf`` and costs decrease), so we read it
as "the cost improved by less than ``R_tol``", relative to the previous cost:

* stop with ``M`` when its solution is already good enough: every obstacle
  cleared by ``clearance_mm`` (on ``n_check`` dense samples), start/goal
  errors below ``endpoint_tol_rad`` and the joint ranges respected (the paper's "if the corresponding solution is
  sufficiently far from the obstacles, this choice already defines the
  optimal solution"); with no obstacle that is the closed form, ``M = 1``;
* otherwise stop when enrolling component ``M`` lowered the cost by less
  than ``R_tol * r_{M-1}``: component ``M`` is then *not* enrolled and the
  ``M - 1`` solution is kept (fewer components, the more human-like); the
  good-enough test comes first, so a component that makes the solution
  acceptable (e.g. brings a free motion back into the joint ranges at no
  cost gain) is always kept;
* stop at ``M = s_max``.

Recorded: ``M`` enrolled, the cost after each ``M`` tried, the cost ``r_0``
of the best trajectory without components (``q_bar`` only, the reference of
the "share of the cost reduction" of the paper's "the first fPC alone
accounts for 96 % of the cost reduction"), that share
``(r_0 - r_1) / (r_0 - r_final)``, and the runtime.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.config.plan import PlanConfig
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.free_motion import FreeMotion
from pipeline.stages.plan.obstacles import min_distances
from pipeline.stages.plan.optimize import PlanProblem, SolveResult, extend, solve


@dataclass
class IncrementalResult:
    """Outcome of Algorithm 1 for one scenario and variant."""

    x: FloatArray  # decision vector of the kept solution, 7 (M + 1)
    M: int  # components enrolled
    cost_by_M: list[float]  # cost (17) after each M tried (1, 2, ...)
    cost_M0: float  # cost of the q_bar-only trajectory
    first_share: float  # share of the cost reduction given by M = 1
    stop_reason: str
    runtime_s: float
    n_evaluations: int
    solves: list[SolveResult] = field(default_factory=list)
    cost_global: float = float("nan")  # best cost of the optional global search
    runtime_global_s: float = float("nan")

    @property
    def q_bar(self) -> FloatArray:
        """Time-averaged posture of the solution, shape (7,), rad."""
        return self.x[:N_JOINTS]

    @property
    def alpha(self) -> FloatArray:
        """Component weights of the solution, shape (7, M)."""
        return self.x[N_JOINTS:].reshape(-1, N_JOINTS).T


def zero_component_cost(problem: PlanProblem) -> float:
    """Cost (17) of the best ``q_bar``-only trajectory (``M = 0``)."""
    q_bar = 0.5 * ((problem.q0 - problem.off0) + (problem.q_fin - problem.off1))
    f, _ = problem.cost(q_bar, gradient=False)
    return f


def is_satisfied(problem: PlanProblem, x: FloatArray, clearance_mm: float, endpoint_tol_rad: float) -> bool:
    """Good enough to stop: on the dense samples, every obstacle cleared by ``clearance_mm``,
    start/goal within ``endpoint_tol_rad`` and (if imposed) the joint ranges respected."""
    r0, r1 = problem.endpoint_errors(x)
    if max(np.abs(r0).max(), np.abs(r1).max()) > endpoint_tol_rad:
        return False
    q = problem.dense_samples(x)
    if problem.joint_limits is not None:
        lim = problem.joint_limits
        if np.any(q < lim[:, 0] - 1e-9) or np.any(q > lim[:, 1] + 1e-9):
            return False
    if not problem.obstacles.n:
        return True
    m = min_distances(q, problem.geometry, problem.obstacles.centres_mm)
    return bool(np.all(m > problem.obstacles.radii_mm + clearance_mm))


def plan_incremental(problem: PlanProblem, free: FreeMotion, variant: str, settings: PlanConfig) -> IncrementalResult:
    """Algorithm 1 (module docstring) from the closed-form free motion ``free``.

    ``settings`` gives ``smax``, ``R_tol``, ``clearance_mm`` and
    ``endpoint_tol_rad`` (the stopping tests) and the options of each local
    :func:`~pipeline.stages.plan.optimize.solve`.
    """
    start = time.perf_counter()
    R_tol, clearance_mm, endpoint_tol_rad = settings.R_tol, settings.clearance_mm, settings.endpoint_tol_rad
    smax = min(settings.smax, problem.s_max)
    x = problem.initial_x(free, 1)
    cost_M0 = zero_component_cost(problem)
    costs: list[float] = []
    solves: list[SolveResult] = []
    kept = x
    reason = f"reached s_max = {smax}"
    n_ev = 0
    for M in range(1, smax + 1):
        x_init = x if M == 1 else extend(kept, M)
        if M == 1 and is_satisfied(problem, x_init, clearance_mm, endpoint_tol_rad):
            f, _ = problem.cost(x_init, gradient=False)
            costs.append(f)
            kept = x_init
            reason = "closed form already clears every obstacle (within the joint ranges)"
            break
        res = solve(problem, x_init, variant, settings)
        solves.append(res)
        n_ev += res.n_evaluations
        costs.append(res.cost)
        if is_satisfied(problem, res.x, clearance_mm, endpoint_tol_rad):
            kept = res.x
            reason = "obstacles cleared, start/goal met, within the joint ranges"
            break
        if M > 1 and costs[-2] - res.cost < R_tol * costs[-2]:
            reason = f"M = {M} improved the cost by less than R_tol = {R_tol:g} (relative): not enrolled"
            break
        kept = res.x
    M_kept = kept.size // N_JOINTS - 1
    r_final = costs[M_kept - 1]
    denom = cost_M0 - r_final
    share = (cost_M0 - costs[0]) / denom if denom > 0 else float("nan")
    return IncrementalResult(
        x=kept,
        M=M_kept,
        cost_by_M=costs,
        cost_M0=cost_M0,
        first_share=float(share),
        stop_reason=reason,
        runtime_s=time.perf_counter() - start,
        n_evaluations=n_ev,
        solves=solves,
    )


def global_search(
    problem: PlanProblem, result: IncrementalResult, variant: str, settings: PlanConfig, seed: int
) -> IncrementalResult:
    """Multi-start around the local optimum at the enrolled ``M`` (beyond the paper).

    ``settings.global_starts`` starts perturb the weights of components
    ``2..M`` (the ones avoidance uses) by ``N(0, global_sigma^2)``, drawn
    from a generator seeded with ``seed``; each is solved locally and the
    best solution replaces the local one only if its cost is lower. Fills
    ``cost_global`` and ``runtime_global_s``; returns the (possibly improved)
    result.
    """
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    best_x, best_f = result.x, result.cost_by_M[result.M - 1]
    if result.M >= 2 and problem.obstacles.n:
        for _ in range(settings.global_starts):
            x0 = result.x.copy()
            x0[2 * N_JOINTS :] += rng.normal(0.0, settings.global_sigma, x0.size - 2 * N_JOINTS)
            res = solve(problem, x0, variant, settings)
            if res.cost < best_f and np.all(np.isfinite(res.x)):
                best_x, best_f = res.x, res.cost
    result.cost_global = float(best_f)
    result.runtime_global_s = time.perf_counter() - start
    result.x = best_x
    return result
