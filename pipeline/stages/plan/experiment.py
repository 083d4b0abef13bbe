"""The planning experiments: every selected scenario end to end, checks, closed form, Algorithm 1, figures of merit.

:func:`plan_all` plans the scenarios ``plan.*`` selects, one after the
other; :func:`plan_scenario` turns one (task, obstacle count, placement) into
one result record (:class:`~pipeline.core.artifacts.plan.PlanResult`) per
variant (``penalty``, ``exact``) and their trajectories. Bad input
(start/goal outside the joint ranges, an obstacle containing the start or
goal arm or the shoulder, a basis with fewer components than ``plan.smax``,
an obstacle that could not be placed) gives rows with ``status = "failed"``
and a ``message`` saying why, never an exception, so the other scenarios
still run. A scenario whose solution does not clear every obstacle, misses
start/goal by more than ``endpoint_tol_rad`` or leaves the joint ranges is
``failed`` too, with its trajectory kept for inspection.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from pipeline.config.arm import ArmConfig
from pipeline.config.plan import GlobalSearch, PlanConfig
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import N_JOINTS, ArmGeometry
from pipeline.core.motion.humanlike import human_likeness
from pipeline.core.motion.records import PlanResult
from pipeline.core.motion.trajectory import BasisInterpolant, Trajectory
from pipeline.core.vocabulary.columns import JOINT_COLUMNS, POSITION_COLUMNS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.free_motion import FreeMotion, closed_form, endpoint_values
from pipeline.stages.plan.incremental import IncrementalResult, global_search, is_satisfied, plan_incremental
from pipeline.stages.plan.obstacles import ObstacleField, min_distances
from pipeline.stages.plan.optimize import PlanProblem
from pipeline.stages.plan.scenarios import ScenarioData, place_on_free_path

log = logging.getLogger(__name__)


def planner_geometry(plan: PlanConfig, arm: ArmConfig) -> ArmGeometry:
    """The planner's arm: ``plan.upper_arm_mm``, ``plan.forearm_mm``, ``plan.shoulder_mm``, ``arm.hand_length_mm``."""
    x, y, z = (float(v) for v in plan.shoulder_mm)  # the config checks that it holds 3 coordinates
    return ArmGeometry(
        l_ua_mm=float(plan.upper_arm_mm),
        l_fa_mm=float(plan.forearm_mm),
        l_hand_mm=float(arm.hand_length_mm),
        shoulder_mm=(x, y, z),
    )


@dataclass
class VariantOutcome:
    """One planned variant of a scenario: its result record and, if planned, its motion."""

    variant: str
    row: PlanResult
    trajectory: Trajectory | None = None
    result: IncrementalResult | None = None


@dataclass
class ScenarioOutcome:
    """All variants of one scenario, with the free motion and the placed obstacles."""

    task: str
    n_obstacles: int
    placement: str
    spheres_mm: FloatArray  # (N, 4) as planned
    free: Trajectory | None
    variants: list[VariantOutcome] = field(default_factory=list)

    @property
    def key(self) -> str:
        return f"{self.task}_obs{self.n_obstacles}_{self.placement}"


def output_times(settings: PlanConfig) -> FloatArray:
    """The ``plan.n_output`` sample times on ``[0, plan.duration_s]`` (s) of the outputs and the dense checks."""
    return np.linspace(0.0, settings.duration_s, settings.n_output)


def plan_all(
    settings: PlanConfig,
    geometry: ArmGeometry,
    joint_limits: FloatArray,
    seed: int,
    interp: BasisInterpolant,
    data: ScenarioData,
) -> list[ScenarioOutcome]:
    """Every scenario ``settings`` selects (tasks x obstacle counts x placements, all its variants), logged."""
    outcomes = []
    for task in settings.tasks():
        for n_obs in settings.obstacle_counts():
            for placement in settings.placements():
                outcome = plan_scenario(settings, geometry, joint_limits, seed, interp, data, task, n_obs, placement,
                                        settings.variants())
                for v in outcome.variants:
                    r = v.row
                    level = logging.INFO if r.status == "ok" else logging.WARNING
                    log.log(level, "plan %s %s: %s M=%d dist=%s free=%s err=%.1e/%.1e %.0f ms %s", outcome.key,
                            v.variant, r.status, r.M, _fmt(r.min_distance_mm), _fmt(r.min_distance_free_mm),
                            r.start_error_rad, r.goal_error_rad, 1e3 * r.runtime_s, r.message)
                outcomes.append(outcome)
    return outcomes


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.0f}" for v in values) + "]"


@dataclass(frozen=True)
class _Scenario:
    """What the rows of every variant of a scenario share, as far as planning got.

    ``table`` (Table 2's spheres, (N, 4) mm) is empty until read; ``free``,
    ``spheres_mm`` (as planned) and ``min_distance_free_mm`` (N,) come with
    the placed obstacles (None before).
    """

    task: str
    n_obstacles: int
    placement: str
    duration_s: float
    interp: BasisInterpolant
    table: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    free: FreeMotion | None = None
    spheres_mm: FloatArray | None = None
    min_distance_free_mm: FloatArray | None = None

    def failed_row(self, variant: str, message: str) -> PlanResult:
        """The record of a variant that could not be planned."""
        if self.free is None:
            return PlanResult(task=self.task, n_obstacles=self.n_obstacles, placement=self.placement, variant=variant,
                              status="failed", message=message, obstacles_table=self.table.tolist(),
                              duration_s=self.duration_s, basis_window=list(self.interp.window),
                              time_warp=str(self.interp.warp))
        return self.planned_row(variant, status="failed", message=message)

    def planned_row(self, variant: str, **figures) -> PlanResult:
        """The record of a variant with the free motion's facts and ``figures`` (the planned motion's)."""
        # The free motion, the placed spheres and their distances are set together.
        assert self.free is not None and self.spheres_mm is not None and self.min_distance_free_mm is not None
        return PlanResult(
            task=self.task, n_obstacles=self.n_obstacles, placement=self.placement, variant=variant,
            obstacles=self.spheres_mm.tolist(), obstacles_table=self.table.tolist(),
            min_distance_free_mm=self.min_distance_free_mm.tolist(),
            free_hits=bool(np.any(self.min_distance_free_mm < self.spheres_mm[:, 3])),
            fallback_joints=self.free.fallback_joints, closed_form_exact=bool(self.free.exact.all()),
            duration_s=self.duration_s, basis_window=list(self.interp.window), time_warp=str(self.interp.warp),
            **figures,
        )


def _limit_violation(q: FloatArray, limits: FloatArray) -> str:
    low = q < limits[:, 0] - 1e-12
    high = q > limits[:, 1] + 1e-12
    bad = np.flatnonzero(low | high)
    return ", ".join(f"q{j + 1}={q[j]:.3f} not in [{limits[j, 0]:g}, {limits[j, 1]:g}]" for j in bad)


def plan_scenario(
    settings: PlanConfig,
    geometry: ArmGeometry,
    joint_limits: FloatArray,
    seed: int,
    interp: BasisInterpolant,
    data: ScenarioData,
    task: str,
    n_obs: int,
    placement: str,
    variants: Sequence[str],
) -> ScenarioOutcome:
    """Plan one scenario for every variant (module docstring); never raises on bad input.

    Parameters
    ----------
    settings : PlanConfig
    geometry : ArmGeometry
        The planner's arm (:func:`planner_geometry`).
    joint_limits : array, shape (7, 2)
        ``D_q`` (rad).
    seed : int
        Seed of the multistart search.
    interp : BasisInterpolant
        The basis over its window.
    data : ScenarioData
    task, n_obs, placement, variants
        The scenario and the variants to plan.

    Notes
    -----
    BLAS is limited to one thread meanwhile: the optimiser's linear algebra
    is on 20-30 variables, where OpenBLAS worker threads only add
    synchronisation, and on a loaded machine their busy-waiting can make
    SLSQP iterations orders of magnitude slower.
    """
    task, n_obs, placement, variants = str(task), int(n_obs), str(placement), [str(v) for v in variants]
    with threadpool_limits(limits=1, user_api="blas"):
        scenario = _Scenario(task, n_obs, placement, settings.duration_s, interp)
        outcome = ScenarioOutcome(task, n_obs, placement, np.zeros((0, 4)), None)

        def fail(message: str) -> ScenarioOutcome:  # rows with what `scenario` holds by then
            outcome.variants.extend(VariantOutcome(v, scenario.failed_row(v, message)) for v in variants)
            return outcome

        if task not in data.poses:
            return fail(f"task {task} is not in the scenario file")
        q0, qf = data.poses[task]
        for name, q in (("start", q0), ("goal", qf)):
            bad = _limit_violation(q, joint_limits)
            if bad:
                return fail(f"{name} pose outside the joint ranges: {bad}")
        table = data.obstacles.get(task, {}).get(n_obs, np.zeros((0, 4))) if n_obs else np.zeros((0, 4))
        if n_obs and table.shape[0] != n_obs:
            return fail(f"the scenario file has no {n_obs}-obstacle set for {task}")
        scenario = _Scenario(task, n_obs, placement, settings.duration_s, interp, table=table)
        t_out = output_times(settings)
        e0, e1 = endpoint_values(interp.evaluate(np.array([0.0, 1.0])))
        start_clock = time.perf_counter()
        free = closed_form(q0, qf, e0, e1, min_delta=settings.min_delta)
        free_runtime = time.perf_counter() - start_clock
        free_traj = Trajectory(interp, free.q_bar, free.alpha, settings.duration_s)
        outcome.free = free_traj
        q_free = free_traj.positions(t_out)
        pts_free = forward_kinematics(q_free, geometry).points_mm
        pts_start = forward_kinematics(q0, geometry).points_mm[0]
        pts_goal = forward_kinematics(qf, geometry).points_mm[0]
        spheres = table.copy()
        if placement == "on_free_path":
            for i in range(spheres.shape[0]):
                try:
                    spheres[i, :3] = place_on_free_path(spheres[i, :3], spheres[i, 3], pts_free, pts_start, pts_goal,
                                                        placed=spheres[:i])
                except Exception as exc:  # DataError: no admissible point
                    return fail(f"obstacle {i + 1}: {exc}")
        outcome.spheres_mm = spheres
        centres, radii = spheres[:, :3], spheres[:, 3]
        d_free = min_distances(q_free, geometry, centres)
        scenario = _Scenario(task, n_obs, placement, settings.duration_s, interp, table=table, free=free,
                             spheres_mm=spheres, min_distance_free_mm=d_free)
        for i in range(spheres.shape[0]):
            for name, q in (("start", q0), ("goal", qf)):
                d = min_distances(q[None], geometry, centres[i : i + 1])[0]
                if d <= radii[i]:
                    return fail(f"obstacle {i + 1} ({spheres[i].tolist()}) contains the arm at the {name} pose "
                                f"(distance {d:.1f} mm <= radius {radii[i]:g} mm): infeasible")
            if np.linalg.norm(centres[i] - np.asarray(geometry.shoulder_mm)) <= radii[i]:
                return fail(f"obstacle {i + 1} contains the shoulder: infeasible")
        if n_obs and interp.n_components < settings.smax:
            return fail(f"the basis has {interp.n_components} components, fewer than plan.smax = {settings.smax}")
        field_ = ObstacleField.from_config(centres, radii, settings)
        offset = free.alpha if free.fallback.any() else None
        if offset is not None:  # only the fallback joints' weights are frozen
            offset = np.where(free.fallback[:, None], free.alpha, 0.0)
        for v in variants:
            clock = time.perf_counter()
            problem = PlanProblem.from_config(settings, interp, q0, qf, field_, geometry, joint_limits, offset)
            res = plan_incremental(problem, free, v, settings)
            # `on_failure`: a local minimum that leaves an obstacle hit gets the multistart search.
            failed = settings.global_search == GlobalSearch.on_failure and not is_satisfied(
                problem, res.x, settings.clearance_mm, settings.endpoint_tol_rad)
            if (settings.global_search == GlobalSearch.multistart or failed) and n_obs:
                res = global_search(problem, res, v, settings, seed)
            runtime = time.perf_counter() - clock + free_runtime
            if settings.global_search == GlobalSearch.multistart and np.isfinite(res.runtime_global_s):
                runtime -= res.runtime_global_s  # reported apart, as runtime_global_s
            traj = _to_trajectory(interp, problem, res.x, settings.duration_s)
            row = _evaluate(scenario, v, traj, res, runtime, t_out, q0, qf, geometry, joint_limits, settings)
            outcome.variants.append(VariantOutcome(v, row, traj, res))
        return outcome


def _to_trajectory(interp: BasisInterpolant, problem: PlanProblem, x: FloatArray, duration_s: float) -> Trajectory:
    """The planned trajectory, with any frozen fallback weights folded back into alpha."""
    q_bar, alpha = problem.unpack(x)
    if problem.offset_alpha is not None:
        K = max(alpha.shape[1], problem.offset_alpha.shape[1])
        full = np.zeros((N_JOINTS, K))
        full[:, : alpha.shape[1]] += alpha
        full[:, : problem.offset_alpha.shape[1]] += problem.offset_alpha
        alpha = full
    return Trajectory(interp, q_bar.copy(), alpha.copy(), duration_s)


def min_duration(traj: Trajectory, t_out: FloatArray, max_speed: float, max_acc: float) -> float:
    """Time-optimal linear retiming of a planned path (beyond the paper).

    The path in joint space does not depend on ``t'_fin`` (eq. 10 only warps
    time linearly; start, goal and obstacle distances are geometric), and
    speeds scale as ``1/T``, accelerations as ``1/T^2``. So the shortest
    duration that keeps every joint within ``max_speed`` (rad/s) and
    ``max_acc`` (rad/s^2) is, in closed form,
    ``T* = max(T max|q'| / v_max, T sqrt(max|q''| / a_max))`` for the
    trajectory planned with duration ``T``.
    """
    T = traj.duration_s
    v = float(np.abs(traj.speeds(t_out)).max())
    a = float(np.abs(traj.derivative(t_out, 2)).max())
    return max(T * v / max_speed, T * np.sqrt(a / max_acc))


def _evaluate(
    scenario: _Scenario,
    variant: str,
    traj: Trajectory,
    res: IncrementalResult,
    runtime_s: float,
    t_out: FloatArray,
    q0: FloatArray,
    qf: FloatArray,
    geo: ArmGeometry,
    lim: FloatArray,
    settings: PlanConfig,
) -> PlanResult:
    """The record of a planned variant: dense checks and human-likeness figures of its trajectory."""
    spheres = scenario.spheres_mm
    assert spheres is not None  # a planned scenario has its obstacles placed
    centres, radii = spheres[:, :3], spheres[:, 3]
    q = traj.positions(t_out)
    start_err = float(np.abs(q[0] - q0).max())
    goal_err = float(np.abs(q[-1] - qf).max())
    d = min_distances(q, geo, centres)
    cleared = bool(np.all(d > radii))
    within = bool(np.all((q >= lim[:, 0] - 1e-9) & (q <= lim[:, 1] + 1e-9)))
    v = traj.speeds(t_out)
    hl = human_likeness(t_out, v, traj.jerk(t_out))
    problems = []
    for i in np.flatnonzero(d <= radii):
        problems.append(f"obstacle {i + 1} not cleared (min distance {d[i]:.1f} mm <= radius {radii[i]:g} mm)")
    if max(start_err, goal_err) > settings.endpoint_tol_rad:
        problems.append(f"start/goal error {max(start_err, goal_err):.2e} rad > {settings.endpoint_tol_rad:g}")
    if settings.joint_limits and not within:
        problems.append("leaves the joint ranges")
    success = not problems
    return scenario.planned_row(
        variant,
        status="ok" if success else "failed",
        message="; ".join(problems) if problems else "",
        success=success,
        M=res.M,
        start_error_rad=start_err,
        goal_error_rad=goal_err,
        min_distance_mm=d.tolist(),
        cleared=cleared,
        within_joint_limits=within,
        cost_by_M=[float(c) for c in res.cost_by_M],
        cost_M0=float(res.cost_M0),
        first_component_share=float(res.first_share),
        stop_reason=res.stop_reason,
        runtime_s=runtime_s,
        n_evaluations=int(res.n_evaluations),
        cost_global=float(res.cost_global),
        runtime_global_s=float(res.runtime_global_s),
        jerk_norm_rad=hl.jerk_norm_rad,
        jerk_integral_rad2_s5=hl.jerk_integral_rad2_s5,
        dimensionless_jerk=hl.dimensionless_jerk,
        log_dimensionless_jerk=hl.log_dimensionless_jerk,
        sparc=hl.sparc,
        speed_peaks=hl.speed_peaks,
        min_jerk_r2=[float(x) if math.isfinite(x) else float("nan") for x in hl.min_jerk_r2],
        speed_min_jerk_r2=hl.speed_min_jerk_r2,
        start_speed_rad_s=float(np.abs(v[0]).max()),
        end_speed_rad_s=float(np.abs(v[-1]).max()),
        peak_speed_rad_s=float(np.abs(v).max()),
        min_duration_s=min_duration(traj, t_out, settings.max_joint_speed_rad_s, settings.max_joint_acc_rad_s2),
    )


def trajectory_frame(outcome: ScenarioOutcome, settings: PlanConfig, geometry: ArmGeometry) -> pd.DataFrame:
    """Sampled trajectories of a scenario: the free motion (variant ``free``) and each planned variant.

    Columns of :data:`~pipeline.core.artifacts.plan.TRAJECTORIES_SCHEMA`, at
    :func:`output_times`; empty when the scenario has no free motion.
    """
    t = output_times(settings)
    frames = []
    trajs = ([("free", outcome.free)] if outcome.free is not None else []) + [
        (v.variant, v.trajectory) for v in outcome.variants if v.trajectory is not None
    ]
    for name, traj in trajs:
        q = traj.positions(t)
        pts = forward_kinematics(q, geometry).points_mm.reshape(t.size, -1)
        df = pd.DataFrame(np.column_stack([q, pts]), columns=list(JOINT_COLUMNS) + list(POSITION_COLUMNS))
        df.insert(0, "time_s", t)
        df.insert(0, "sample", np.arange(t.size, dtype=np.int32))
        df.insert(0, "variant", name)
        df.insert(0, "placement", outcome.placement)
        df.insert(0, "n_obstacles", np.int8(outcome.n_obstacles))
        df.insert(0, "task", outcome.task)
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
