"""One planning scenario end to end: checks, closed form, Algorithm 1, figures of merit.

:func:`plan_scenario` turns (task, obstacle count, placement) into one result
row per variant (``penalty``, ``exact``) and their sampled trajectories.
Bad input (start/goal outside the joint ranges, an obstacle containing the
start or goal arm or the shoulder, a basis with fewer components than
``plan.smax``, an obstacle that could not be placed) gives rows with
``status = "failed"`` and a ``message`` saying why, never an exception, so the
other scenarios still run. A scenario whose solution does not clear every
obstacle, misses start/goal by more than ``endpoint_tol_rad`` or leaves the
joint ranges is ``failed`` too, with its trajectory kept for inspection.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from threadpoolctl import threadpool_limits

from pipeline.core.arm import N_JOINTS, POINT_NAMES, ArmGeometry, forward_kinematics
from pipeline.core.types import FloatArray
from pipeline.core.schemas import JOINT_COLUMNS
from pipeline.stages.plan.free_motion import closed_form
from pipeline.stages.plan.humanlike import human_likeness
from pipeline.stages.plan.incremental import IncrementalResult, global_search, is_satisfied, plan_incremental
from pipeline.stages.plan.obstacles import ObstacleField, min_distances
from pipeline.stages.plan.optimize import PlanProblem
from pipeline.stages.plan.scenarios import ScenarioData, place_on_free_path
from pipeline.stages.plan.trajectory import BasisInterpolant, Trajectory

RESULTS_SCHEMA = pa.schema(
    [
        pa.field("task", pa.string()),
        pa.field("n_obstacles", pa.int8()),
        pa.field("placement", pa.string()),
        pa.field("variant", pa.string()),
        pa.field("status", pa.string()),  # ok | failed
        pa.field("message", pa.string()),
        pa.field("success", pa.bool_()),  # cleared, start/goal within tolerance, within D_q
        pa.field("M", pa.int8()),  # components enrolled (0 when not planned)
        pa.field("start_error_rad", pa.float64()),  # max |q(0) - q0| over joints
        pa.field("goal_error_rad", pa.float64()),  # max |q(T) - q_fin| over joints
        pa.field("obstacles", pa.list_(pa.list_(pa.float64()))),  # [x_mm, y_mm, z_mm, radius_mm] as planned
        pa.field("obstacles_table", pa.list_(pa.list_(pa.float64()))),  # Table 2 spheres before placement
        pa.field("min_distance_mm", pa.list_(pa.float64())),  # per obstacle, with avoidance
        pa.field("min_distance_free_mm", pa.list_(pa.float64())),  # per obstacle, free motion (no avoidance)
        pa.field("cleared", pa.bool_()),  # every min_distance_mm > radius
        pa.field("free_hits", pa.bool_()),  # some min_distance_free_mm < radius
        pa.field("within_joint_limits", pa.bool_()),
        pa.field("cost_by_M", pa.list_(pa.float64())),  # cost (17) after M = 1, 2, ... (rad^2)
        pa.field("cost_M0", pa.float64()),  # cost of the q_bar-only trajectory
        pa.field("first_component_share", pa.float64()),  # (r0 - r1) / (r0 - r_final)
        pa.field("stop_reason", pa.string()),
        pa.field("runtime_s", pa.float64()),  # closed form + Algorithm 1
        pa.field("n_evaluations", pa.int32()),  # cost/gradient evaluations
        pa.field("cost_global", pa.float64()),  # multistart search (NaN when off)
        pa.field("runtime_global_s", pa.float64()),
        pa.field("fallback_joints", pa.list_(pa.int8())),  # joints whose S_1(1) - S_1(0) was ~0
        pa.field("closed_form_exact", pa.bool_()),
        pa.field("duration_s", pa.float64()),
        pa.field("basis_window", pa.list_(pa.float64())),  # [a, b] of the basis time the motion spans
        pa.field("time_warp", pa.string()),  # linear | minjerk: how the motion's time maps onto the window
        pa.field("jerk_norm_rad", pa.float64()),  # paper-style, 1 ms time base (humanlike.py)
        pa.field("jerk_integral_rad2_s5", pa.float64()),
        pa.field("dimensionless_jerk", pa.float64()),
        pa.field("log_dimensionless_jerk", pa.float64()),
        pa.field("sparc", pa.float64()),
        pa.field("speed_peaks", pa.list_(pa.int8())),  # per joint
        pa.field("min_jerk_r2", pa.list_(pa.float64())),  # per joint
        pa.field("speed_min_jerk_r2", pa.float64()),
        pa.field("start_speed_rad_s", pa.float64()),  # max |q'| over joints at t = 0
        pa.field("end_speed_rad_s", pa.float64()),  # ... at t = t'_fin
        pa.field("peak_speed_rad_s", pa.float64()),  # max |q'| over joints and time
        pa.field("min_duration_s", pa.float64()),  # shortest t'_fin of the same path within the speed/acc limits
    ]
)

POSITION_COLUMNS = tuple(f"{p}_{c}_mm" for p in POINT_NAMES for c in "xyz")


@dataclass(frozen=True)
class PlanSettings:
    """The numeric options of the plan stage (from ``cfg.plan`` and ``cfg.arm``)."""

    geometry: ArmGeometry
    joint_limits: FloatArray  # (7, 2) rad
    duration_s: float = 1.5
    rho: float = 0.1
    potential: str = "penetration"
    penetration_weight: float = 10.0
    softmin_mm: float = 2.0
    weight_reg: float = 1e-4
    rest_weight: float = 0.0
    use_joint_limits: bool = True
    min_delta: float = 0.01
    smax: int = 4
    R_tol: float = 0.05
    clearance_mm: float = 5.0
    endpoint_tol_rad: float = 1e-3
    method: str = "slsqp"
    max_iter: int = 200
    tol: float = 1e-9
    n_eval: int = 100
    n_limit: int = 100
    limit_margin_rad: float = 0.005
    n_output: int = 200
    global_search: str = "none"
    global_starts: int = 8
    global_sigma: float = 0.5
    max_joint_speed_rad_s: float = 3.0
    max_joint_acc_rad_s2: float = 20.0
    seed: int = 0

    @classmethod
    def from_config(cls, cfg: Any) -> "PlanSettings":
        p = cfg.plan
        geometry = ArmGeometry(
            l_ua_mm=float(p.upper_arm_mm),
            l_fa_mm=float(p.forearm_mm),
            l_hand_mm=float(cfg.arm.hand_length_mm),
            shoulder_mm=tuple(float(v) for v in p.shoulder_mm),
        )
        return cls(
            geometry=geometry,
            joint_limits=np.asarray(cfg.arm.joint_limits_rad, dtype=float),
            duration_s=float(p.duration_s), rho=float(p.rho), potential=str(p.potential),
            penetration_weight=float(p.penetration_weight), softmin_mm=float(p.softmin_mm),
            weight_reg=float(p.weight_reg), rest_weight=float(p.rest_weight), use_joint_limits=bool(p.joint_limits), min_delta=float(p.min_delta),
            smax=int(p.smax), R_tol=float(p.R_tol), clearance_mm=float(p.clearance_mm),
            endpoint_tol_rad=float(p.endpoint_tol_rad), method=str(p.method), max_iter=int(p.max_iter),
            tol=float(p.tol), n_eval=int(p.n_eval), n_limit=int(p.n_limit), limit_margin_rad=float(p.limit_margin_rad), n_output=int(p.n_output),
            global_search=str(p.global_search), global_starts=int(p.global_starts),
            global_sigma=float(p.global_sigma), max_joint_speed_rad_s=float(p.max_joint_speed_rad_s),
            max_joint_acc_rad_s2=float(p.max_joint_acc_rad_s2), seed=int(cfg.seed),
        )


@dataclass
class VariantOutcome:
    """One planned variant of a scenario."""

    variant: str
    row: dict[str, Any]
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


def _empty_row(task: str, n_obs: int, placement: str, variant: str, settings: PlanSettings) -> dict[str, Any]:
    nan = float("nan")
    return {
        "task": task, "n_obstacles": n_obs, "placement": placement, "variant": variant,
        "status": "failed", "message": "", "success": False, "M": 0,
        "start_error_rad": nan, "goal_error_rad": nan, "obstacles": [], "obstacles_table": [],
        "min_distance_mm": [], "min_distance_free_mm": [], "cleared": False, "free_hits": False,
        "within_joint_limits": False, "cost_by_M": [], "cost_M0": nan, "first_component_share": nan,
        "stop_reason": "", "runtime_s": nan, "n_evaluations": 0, "cost_global": nan,
        "runtime_global_s": nan, "fallback_joints": [], "closed_form_exact": False,
        "duration_s": settings.duration_s, "basis_window": [], "time_warp": "", "jerk_norm_rad": nan, "jerk_integral_rad2_s5": nan,
        "dimensionless_jerk": nan, "log_dimensionless_jerk": nan, "sparc": nan, "speed_peaks": [],
        "min_jerk_r2": [], "speed_min_jerk_r2": nan, "start_speed_rad_s": nan, "end_speed_rad_s": nan,
        "peak_speed_rad_s": nan, "min_duration_s": nan,
    }


def _limit_violation(q: FloatArray, limits: FloatArray) -> str:
    low = q < limits[:, 0] - 1e-12
    high = q > limits[:, 1] + 1e-12
    bad = np.flatnonzero(low | high)
    return ", ".join(f"q{j + 1}={q[j]:.3f} not in [{limits[j, 0]:g}, {limits[j, 1]:g}]" for j in bad)


def _endpoint_values(interp: BasisInterpolant) -> tuple[FloatArray, FloatArray]:
    ends = interp.evaluate(np.array([0.0, 1.0]))
    return ends[:, :, 0], ends[:, :, 1]


def plan_scenario(
    settings: PlanSettings,
    interp: BasisInterpolant,
    data: ScenarioData,
    task: str,
    n_obs: int,
    placement: str,
    variants: list[str],
) -> ScenarioOutcome:
    """Plan one scenario for every variant (module docstring); never raises on bad input.

    BLAS is limited to one thread meanwhile: the optimiser's linear algebra
    is on 20-30 variables, where OpenBLAS worker threads only add
    synchronisation, and on a loaded machine their busy-waiting made SLSQP
    iterations ~1000x slower (measured: 1.3 s against 1 ms per scenario).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _plan_scenario(settings, interp, data, task, n_obs, placement, variants)


def _plan_scenario(
    settings: PlanSettings,
    interp: BasisInterpolant,
    data: ScenarioData,
    task: str,
    n_obs: int,
    placement: str,
    variants: list[str],
) -> ScenarioOutcome:
    rows = {v: _empty_row(task, n_obs, placement, v, settings) for v in variants}
    for r in rows.values():
        r["basis_window"] = list(interp.window)
        r["time_warp"] = interp.warp
    outcome = ScenarioOutcome(task, n_obs, placement, np.zeros((0, 4)), None)

    def fail(message: str) -> ScenarioOutcome:
        for v in variants:
            rows[v]["message"] = message
            outcome.variants.append(VariantOutcome(v, rows[v]))
        return outcome

    if task not in data.poses:
        return fail(f"task {task} is not in the scenario file")
    q0, qf = data.poses[task]
    for name, q in (("start", q0), ("goal", qf)):
        bad = _limit_violation(q, settings.joint_limits)
        if bad:
            return fail(f"{name} pose outside the joint ranges: {bad}")
    table = data.obstacles.get(task, {}).get(n_obs, np.zeros((0, 4))) if n_obs else np.zeros((0, 4))
    if n_obs and table.shape[0] != n_obs:
        return fail(f"the scenario file has no {n_obs}-obstacle set for {task}")
    for r in rows.values():
        r["obstacles_table"] = table.tolist()
    geo = settings.geometry
    t_out = np.linspace(0.0, settings.duration_s, settings.n_output)
    e0, e1 = _endpoint_values(interp)
    start_clock = time.perf_counter()
    free = closed_form(q0, qf, e0, e1, min_delta=settings.min_delta)
    free_runtime = time.perf_counter() - start_clock
    free_traj = Trajectory(interp, free.q_bar, free.alpha, settings.duration_s)
    outcome.free = free_traj
    q_free = free_traj.positions(t_out)
    pts_free = forward_kinematics(q_free, geo).points_mm
    pts_start = forward_kinematics(q0, geo).points_mm[0]
    pts_goal = forward_kinematics(qf, geo).points_mm[0]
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
    d_free = min_distances(q_free, geo, centres)
    for r in rows.values():
        r["obstacles"] = spheres.tolist()
        r["min_distance_free_mm"] = d_free.tolist()
        r["free_hits"] = bool(np.any(d_free < radii))
        r["fallback_joints"] = free.fallback_joints
        r["closed_form_exact"] = bool(free.exact.all())
    for i in range(spheres.shape[0]):
        for name, q in (("start", q0), ("goal", qf)):
            d = min_distances(q[None], geo, centres[i : i + 1])[0]
            if d <= radii[i]:
                return fail(f"obstacle {i + 1} ({spheres[i].tolist()}) contains the arm at the {name} pose "
                            f"(distance {d:.1f} mm <= radius {radii[i]:g} mm): infeasible")
        if np.linalg.norm(centres[i] - np.asarray(geo.shoulder_mm)) <= radii[i]:
            return fail(f"obstacle {i + 1} contains the shoulder: infeasible")
    if n_obs and interp.n_components < settings.smax:
        return fail(f"the basis has {interp.n_components} components, fewer than plan.smax = {settings.smax}")
    field_ = ObstacleField(centres, radii, form=settings.potential, kappa=settings.penetration_weight,
                           softmin_mm=settings.softmin_mm)
    offset = free.alpha if free.fallback.any() else None
    if offset is not None:  # only the fallback joints' weights are frozen
        offset = np.where(free.fallback[:, None], free.alpha, 0.0)
    for v in variants:
        clock = time.perf_counter()
        problem = PlanProblem(
            interp, settings.duration_s, q0, qf, field_, geo, rho=settings.rho, weight_reg=settings.weight_reg,
            rest_weight=settings.rest_weight,
            joint_limits=settings.joint_limits if settings.use_joint_limits else None,
            n_eval=settings.n_eval, n_limit=settings.n_limit, n_check=settings.n_output, offset_alpha=offset,
        )
        res = plan_incremental(
            problem, free, variant=v, smax=settings.smax, R_tol=settings.R_tol, clearance_mm=settings.clearance_mm,
            endpoint_tol_rad=settings.endpoint_tol_rad, method=settings.method, max_iter=settings.max_iter,
            tol=settings.tol, limit_margin_rad=settings.limit_margin_rad,
        )
        # `on_failure`: a local minimum that leaves an obstacle hit gets the multistart search.
        failed = settings.global_search == "on_failure" and not is_satisfied(
            problem, res.x, settings.clearance_mm, settings.endpoint_tol_rad)
        if (settings.global_search == "multistart" or failed) and n_obs:
            res = global_search(problem, res, variant=v, n_starts=settings.global_starts,
                                sigma=settings.global_sigma, seed=settings.seed, method=settings.method,
                                max_iter=settings.max_iter, tol=settings.tol,
                                limit_margin_rad=settings.limit_margin_rad)
        runtime = time.perf_counter() - clock + free_runtime
        if settings.global_search == "multistart" and np.isfinite(res.runtime_global_s):
            runtime -= res.runtime_global_s  # reported apart, as runtime_global_s
        traj = _to_trajectory(interp, problem, res.x, settings.duration_s)
        rows[v].update(_evaluate(traj, res, t_out, q0, qf, geo, centres, radii, settings))
        rows[v]["runtime_s"] = runtime
        outcome.variants.append(VariantOutcome(v, rows[v], traj, res))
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


def _evaluate(traj, res, t_out, q0, qf, geo, centres, radii, settings) -> dict[str, Any]:
    """Dense checks and human-likeness figures of a planned trajectory."""
    q = traj.positions(t_out)
    start_err = float(np.abs(q[0] - q0).max())
    goal_err = float(np.abs(q[-1] - qf).max())
    d = min_distances(q, geo, centres)
    cleared = bool(np.all(d > radii))
    lim = settings.joint_limits
    within = bool(np.all((q >= lim[:, 0] - 1e-9) & (q <= lim[:, 1] + 1e-9)))
    v = traj.speeds(t_out)
    hl = human_likeness(t_out, v, traj.jerk(t_out))
    problems = []
    for i in np.flatnonzero(d <= radii):
        problems.append(f"obstacle {i + 1} not cleared (min distance {d[i]:.1f} mm <= radius {radii[i]:g} mm)")
    if max(start_err, goal_err) > settings.endpoint_tol_rad:
        problems.append(f"start/goal error {max(start_err, goal_err):.2e} rad > {settings.endpoint_tol_rad:g}")
    if settings.use_joint_limits and not within:
        problems.append("leaves the joint ranges")
    success = not problems
    return {
        "status": "ok" if success else "failed",
        "message": "; ".join(problems) if problems else "",
        "success": success,
        "M": res.M,
        "start_error_rad": start_err,
        "goal_error_rad": goal_err,
        "min_distance_mm": d.tolist(),
        "cleared": cleared,
        "within_joint_limits": within,
        "cost_by_M": [float(c) for c in res.cost_by_M],
        "cost_M0": float(res.cost_M0),
        "first_component_share": float(res.first_share),
        "stop_reason": res.stop_reason,
        "n_evaluations": int(res.n_evaluations),
        "cost_global": float(res.cost_global),
        "runtime_global_s": float(res.runtime_global_s),
        "jerk_norm_rad": hl.jerk_norm_rad,
        "jerk_integral_rad2_s5": hl.jerk_integral_rad2_s5,
        "dimensionless_jerk": hl.dimensionless_jerk,
        "log_dimensionless_jerk": hl.log_dimensionless_jerk,
        "sparc": hl.sparc,
        "speed_peaks": hl.speed_peaks,
        "min_jerk_r2": [float(x) if math.isfinite(x) else float("nan") for x in hl.min_jerk_r2],
        "speed_min_jerk_r2": hl.speed_min_jerk_r2,
        "start_speed_rad_s": float(np.abs(v[0]).max()),
        "end_speed_rad_s": float(np.abs(v[-1]).max()),
        "peak_speed_rad_s": float(np.abs(v).max()),
        "min_duration_s": min_duration(traj, t_out, settings.max_joint_speed_rad_s, settings.max_joint_acc_rad_s2),
    }


def trajectory_frame(outcome: ScenarioOutcome, settings: PlanSettings) -> pd.DataFrame:
    """Sampled trajectories of a scenario: the free motion (variant ``free``) and each planned variant."""
    t = np.linspace(0.0, settings.duration_s, settings.n_output)
    frames = []
    trajs = ([("free", outcome.free)] if outcome.free is not None else []) + [
        (v.variant, v.trajectory) for v in outcome.variants if v.trajectory is not None
    ]
    for name, traj in trajs:
        q = traj.positions(t)
        pts = forward_kinematics(q, settings.geometry).points_mm.reshape(t.size, -1)
        df = pd.DataFrame(np.column_stack([q, pts]), columns=list(JOINT_COLUMNS) + list(POSITION_COLUMNS))
        df.insert(0, "time_s", t)
        df.insert(0, "sample", np.arange(t.size, dtype=np.int32))
        df.insert(0, "variant", name)
        df.insert(0, "placement", outcome.placement)
        df.insert(0, "n_obstacles", np.int8(outcome.n_obstacles))
        df.insert(0, "task", outcome.task)
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


TRAJECTORIES_SCHEMA = pa.schema(
    [pa.field("task", pa.string()), pa.field("n_obstacles", pa.int8()), pa.field("placement", pa.string()),
     pa.field("variant", pa.string()), pa.field("sample", pa.int32()), pa.field("time_s", pa.float64())]
    + [pa.field(q, pa.float64()) for q in JOINT_COLUMNS]
    + [pa.field(c, pa.float64()) for c in POSITION_COLUMNS]
)


def results_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Result rows as an Arrow table with :data:`RESULTS_SCHEMA`."""
    return pa.Table.from_pylist(rows, schema=RESULTS_SCHEMA)


def trajectories_table(frames: list[pd.DataFrame]) -> pa.Table:
    frames = [f for f in frames if len(f)]
    if not frames:
        return TRAJECTORIES_SCHEMA.empty_table()
    return pa.Table.from_pandas(pd.concat(frames, ignore_index=True), schema=TRAJECTORIES_SCHEMA, preserve_index=False)
