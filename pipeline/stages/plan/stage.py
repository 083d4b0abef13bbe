"""The plan stage: human-like motion planning in the space of fPC weights (eq. 10-19).

Reads the fPCA basis (``processed/fpca/<tag>/`` or ``plan.basis``), plans the
selected scenarios (paper Tables 1-2; ``plan.task``, ``plan.obstacles``,
``plan.placement``, ``plan.variant``) one after the other and writes, in
``<run dir>/plan/``:

* ``results.parquet``: one row per scenario and variant
  (:data:`pipeline.stages.plan.experiment.RESULTS_SCHEMA`);
* ``trajectories.parquet``: the sampled free and planned motions;
* ``report.md`` (Tables 3 and 4 beside the paper's) and ``fig10_*.png`` /
  ``fig11_*.png``;
* ``rerun/<task>_obs<n>_<placement>.rrd``, one recording per scenario.

The basis is used over ``plan.basis_window`` of its time (``reach``, the
default: the full window for a point-to-point basis, the reach phase from
the motion onset to the first near-stationary point for one learned from
rest-to-rest trials; ``auto``: ``[0, b]``), and a cropped window is entered
through the minimum-jerk time scaling (``plan.time_warp=auto``) so the
motion starts and ends at rest; see :mod:`pipeline.stages.plan.trajectory`. A
sweep (``-m ... plan.task=T1,T2,T3,T4 plan.obstacles=0,1,2``) writes one job
folder per scenario; ``python -m pipeline.stages.plan.summary <sweep dir>`` gathers
them into ``<sweep dir>/plan_summary/``.

The math lives in the modules of this package: ``trajectory`` (eq. 10),
``free_motion`` (eq. 13-16), ``obstacles`` (eq. 18-19), ``optimize``
(cost 17), ``incremental`` (Algorithm 1), ``kinematics`` (fused FK +
Jacobians, numba), ``scenarios`` (Tables 1-2, placement), ``experiment``
(one scenario end to end), ``humanlike``, ``baseline``
(CHOMP-style comparison), ``report``, ``rrd``, ``summary`` (gathers a sweep).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from pipeline.core.artifacts.fpca import BASIS_FILE, VARIANCE_FILE, fpca_folder, read_basis
from pipeline.core.context import RunContext, selection_from_config
from pipeline.core.errors import ConfigError
from pipeline.core.io import write_table
from pipeline.stages.plan.obstacles import POTENTIALS
from pipeline.stages.plan.optimize import METHODS

log = logging.getLogger(__name__)


def basis_folder(cfg: Any, ctx: RunContext | None) -> Path:
    """Where the basis is read from: ``plan.basis`` or ``processed/fpca/<selection tag>``."""
    if cfg.plan.basis:
        p = Path(cfg.plan.basis).expanduser()
        return p if p.is_absolute() else Path(cfg.paths.root).expanduser().resolve() / p
    return fpca_folder(ctx.processed_dir, selection_from_config(cfg.dataset).tag)


def scenarios_path(cfg: Any) -> Path:
    p = Path(cfg.plan.scenarios_file).expanduser()
    return p if p.is_absolute() else Path(cfg.paths.root).expanduser().resolve() / p


def resolve_window(value: Any, basis=None, warp: str = "auto") -> tuple[float, float]:
    """``plan.basis_window`` -> ``(a, b)``: ``full``, ``auto``, ``reach`` (need the basis) or ``"a,b"``.

    ``auto`` is ``[0, b]`` with :func:`~pipeline.stages.plan.trajectory.auto_window_end`,
    ``reach`` the reach phase of :func:`~pipeline.stages.plan.trajectory.reach_window`
    for the time map ``warp`` (``plan.time_warp``; ``auto`` means ``minjerk``
    there, since the reach window is cropped); without a basis (the start-up
    check) both give ``(0, 1)``.
    """
    from pipeline.stages.plan.trajectory import auto_window_end, reach_window

    text = str(value).strip().lower()
    if text == "full":
        return (0.0, 1.0)
    if text == "auto":
        return (0.0, 1.0) if basis is None else (0.0, auto_window_end(basis))
    if text == "reach":
        return (0.0, 1.0) if basis is None else reach_window(basis, warp="linear" if warp == "linear" else "minjerk")
    try:
        a, b = (float(v) for v in text.strip("[]()").split(","))
    except ValueError:
        raise ConfigError(f"plan.basis_window={value!r}: use full, auto, reach or 'a,b' with 0 <= a < b <= 1") from None
    if not 0.0 <= a < b <= 1.0:
        raise ConfigError(f"plan.basis_window={value!r}: need 0 <= a < b <= 1")
    return (a, b)


def validate(cfg: Any) -> None:
    """Check the plan options at start-up (ConfigError naming the key)."""
    from pipeline.stages.plan.scenarios import selected

    p = cfg.plan
    selected(p)
    resolve_window(p.basis_window)
    if p.time_warp not in ("auto", "linear", "minjerk"):
        raise ConfigError(f"plan.time_warp must be auto, linear or minjerk, got {p.time_warp!r}")
    checks = [
        (p.duration_s > 0, "plan.duration_s must be positive"),
        (p.rho >= 0, "plan.rho must be >= 0"),
        (p.potential in POTENTIALS, f"plan.potential must be one of {POTENTIALS}"),
        (p.method in METHODS, f"plan.method must be one of {METHODS}"),
        (p.smax >= 1, "plan.smax must be >= 1"),
        (p.R_tol >= 0, "plan.R_tol must be >= 0"),
        (p.softmin_mm >= 0, "plan.softmin_mm must be >= 0"),
        (p.penetration_weight >= 0, "plan.penetration_weight must be >= 0"),
        (p.weight_reg >= 0, "plan.weight_reg must be >= 0"),
        (p.rest_weight >= 0, "plan.rest_weight must be >= 0"),
        (p.min_delta > 0, "plan.min_delta must be positive"),
        (p.n_eval >= 10, "plan.n_eval must be >= 10"),
        (p.n_limit >= 2, "plan.n_limit must be >= 2"),
        (p.n_output >= 10, "plan.n_output must be >= 10"),
        (p.max_iter >= 1, "plan.max_iter must be >= 1"),
        (p.global_search in ("none", "multistart", "on_failure"),
         "plan.global_search must be none, multistart or on_failure"),
        (p.global_starts >= 1, "plan.global_starts must be >= 1"),
        (p.max_joint_speed_rad_s > 0 and p.max_joint_acc_rad_s2 > 0, "plan.max_joint_speed_rad_s and "
         "plan.max_joint_acc_rad_s2 must be positive"),
        (len(p.shoulder_mm) == 3, "plan.shoulder_mm must hold 3 coordinates (mm)"),
        (p.upper_arm_mm > 0 and p.forearm_mm > 0, "plan.upper_arm_mm and plan.forearm_mm must be positive"),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(f"{message}, got the value in the plan config")
    path = scenarios_path(cfg)
    if not path.exists():
        raise ConfigError(f"plan.scenarios_file: {path} does not exist")
    if p.basis:
        # A basis named by hand is not made by an earlier stage: check it now, not after the run.
        folder = basis_folder(cfg, None)
        if not (folder / BASIS_FILE).exists():
            raise ConfigError(f"plan.basis: no {BASIS_FILE} in {folder}")


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The fPCA basis files."""
    folder = basis_folder(cfg, ctx)
    return [folder / BASIS_FILE, folder / VARIANCE_FILE]


def run(cfg: Any, ctx: RunContext) -> None:
    """Plan every selected scenario and write the outputs listed in the module docstring."""
    from pipeline.stages.plan.experiment import PlanSettings, plan_scenario, results_table, trajectories_table, trajectory_frame
    from pipeline.stages.plan.report import write_report
    from pipeline.stages.plan.scenarios import load_scenarios, selected
    from pipeline.stages.plan.trajectory import BasisInterpolant

    settings = PlanSettings.from_config(cfg)
    folder = basis_folder(cfg, ctx)
    basis = read_basis(folder)
    window = resolve_window(cfg.plan.basis_window, basis, str(cfg.plan.time_warp))
    interp = BasisInterpolant.from_basis(basis, window, warp=str(cfg.plan.time_warp))
    data = load_scenarios(scenarios_path(cfg))
    tasks, counts, placements, variants = selected(cfg.plan)
    out = ctx.run_dir / "plan"
    log.info("plan: basis %s (%d components, window [%.3f, %.3f] of its time, %s time map), %d task(s) x %d "
             "obstacle count(s) x %d placement(s) x %d variant(s)", folder, interp.n_components, *window, interp.warp, len(tasks),
             len(counts), len(placements), len(variants))
    outcomes = []
    for task in tasks:
        for n_obs in counts:
            for placement in placements:
                outcome = plan_scenario(settings, interp, data, task, n_obs, placement, variants)
                for v in outcome.variants:
                    r = v.row
                    level = logging.INFO if r["status"] == "ok" else logging.WARNING
                    log.log(level, "plan %s %s: %s M=%d dist=%s free=%s err=%.1e/%.1e %.0f ms %s", outcome.key,
                            v.variant, r["status"], r["M"], _fmt(r["min_distance_mm"]), _fmt(r["min_distance_free_mm"]),
                            r["start_error_rad"], r["goal_error_rad"], 1e3 * r["runtime_s"], r["message"])
                outcomes.append(outcome)
    rows = [v.row for o in outcomes for v in o.variants]
    write_table(results_table(rows), out / "results.parquet")
    traj_table = trajectories_table([trajectory_frame(o, settings) for o in outcomes])
    write_table(traj_table, out / "trajectories.parquet")
    write_report(out, results_table(rows).to_pandas(), traj_table.to_pandas(), data.paper,
                 figures=bool(cfg.plan.figures),
                 basis_label=f"{folder} (window [{window[0]:.3f}, {window[1]:.3f}] of the basis time, {interp.warp} time map)")
    if cfg.rerun.enabled:
        from pipeline.stages.plan.rrd import write_scenario_recording

        for o in outcomes:
            if o.free is not None:
                write_scenario_recording(out / "rerun" / f"{o.key}.rrd", o, settings)
    n_ok = sum(r["status"] == "ok" for r in rows)
    log.info("plan: %d/%d rows ok; outputs in %s", n_ok, len(rows), out)


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.0f}" for v in values) + "]"
