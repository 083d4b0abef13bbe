"""The plan stage: human-like motion planning in the space of fPC weights (eq. 10-19).

Reads the fPCA basis (``processed/fpca/<tag>/`` or ``plan.basis``), plans the
selected scenarios (paper Tables 1-2; ``plan.task``, ``plan.obstacles``,
``plan.placement``, ``plan.variant``) one after the other and writes, in
``<run dir>/plan/``:

* ``results.parquet``: one row per scenario and variant, and
  ``trajectories.parquet``: the sampled free and planned motions (the
  contract :mod:`pipeline.core.artifacts.plan`);
* ``report.md`` (Tables 3 and 4 beside the paper's) and ``fig10_*.png`` /
  ``fig11_*.png``;
* ``rerun/<task>_obs<n>_<placement>.rrd``, one recording per scenario.

The basis is used over ``plan.basis_window`` of its time (``reach``, the
default: the full window for a point-to-point basis, the reach phase from
the motion onset to the first near-stationary point for one learned from
rest-to-rest trials; ``auto``: ``[0, b]``), and a cropped window is entered
through the minimum-jerk time scaling (``plan.time_warp=auto``) so the
motion starts and ends at rest; see :mod:`pipeline.core.motion.trajectory`. A
sweep (``-m ... plan.task=T1,T2,T3,T4 plan.obstacles=0,1,2``) writes one job
folder per scenario; ``python -m pipeline.stages.plan.summary <sweep dir>`` gathers
them into ``<sweep dir>/plan_summary/``.

The options are :class:`pipeline.config.plan.PlanConfig`. The math lives in
the modules of this package: ``trajectory`` (eq. 10), ``free_motion``
(eq. 13-16), ``obstacles`` (eq. 18-19), ``optimize`` (cost 17),
``incremental`` (Algorithm 1), ``scenarios`` (Tables 1-2, placement), ``experiment`` (the scenarios end to
end), ``humanlike``; the outputs are written by ``report``, ``figures`` and
``recording``, and ``summary`` gathers a sweep.
"""

from __future__ import annotations

import hashlib
import logging
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.config import Config
from pipeline.core.artifacts.fpca import BASIS_FILE, SCORES_FILE, VARIANCE_FILE, read_basis, read_scores
from pipeline.core.artifacts.plan import plan_folder, trajectories_table, write_results, write_trajectories
from pipeline.core.artifacts.tasks import dataset_task_table
from pipeline.core.runs.context import RunContext
from pipeline.core.vocabulary.errors import ConfigError, StageFailed

if TYPE_CHECKING:
    from pipeline.stages.plan.experiment import ScenarioOutcome

log = logging.getLogger(__name__)


def _named_basis_folder(cfg: Config, basis: str) -> Path:
    """The basis folder named by hand (``plan.basis``): absolute, or relative to ``paths.root``."""
    p = Path(basis).expanduser()
    return p if p.is_absolute() else Path(cfg.paths.root).expanduser().resolve() / p


def _basis_folder(cfg: Config, ctx: RunContext) -> Path:
    """Where the basis is read from: ``plan.basis``, or the fpca stage's output for this run's settings."""
    return _named_basis_folder(cfg, cfg.plan.basis) if cfg.plan.basis else ctx.stage_dir("fpca")


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs plan reads: the fpca stage's, unless ``plan.basis`` names a basis by hand."""
    return () if cfg.plan.basis else ("fpca",)


def settings(cfg: Config) -> dict[str, Any]:
    """What the plan depends on (its output key): plan.*, arm.*, seed, the scenario file by its content
    (``plan.scenarios_file`` is only its path); a hand-named basis by its content."""
    out: dict[str, Any] = {"plan": asdict(cfg.plan), "arm": asdict(cfg.arm), "seed": int(cfg.seed)}
    scenarios = _scenarios_path(cfg)
    out["scenarios_sha256"] = hashlib.sha256(scenarios.read_bytes()).hexdigest() if scenarios.is_file() else None
    if cfg.plan.basis:
        folder = _named_basis_folder(cfg, cfg.plan.basis)
        out["basis_sha256"] = {name: hashlib.sha256((folder / name).read_bytes()).hexdigest()
                               for name in (BASIS_FILE, VARIANCE_FILE) if (folder / name).exists()}
    return out


def _scenarios_path(cfg: Config) -> Path:
    p = Path(cfg.plan.scenarios_file).expanduser()
    return p if p.is_absolute() else Path(cfg.paths.root).expanduser().resolve() / p


def validate(cfg: Config) -> None:
    """The checks that need files (the options' own are :class:`pipeline.config.plan.PlanConfig`'s)."""
    path = _scenarios_path(cfg)
    if not path.exists():
        raise ConfigError(f"plan.scenarios_file: {path} does not exist")
    if cfg.plan.basis:
        # A basis named by hand is not made by an earlier stage: check it now, not after the run.
        folder = _named_basis_folder(cfg, cfg.plan.basis)
        if not (folder / BASIS_FILE).exists():
            raise ConfigError(f"plan.basis: no {BASIS_FILE} in {folder}")
    elif cfg.fpca.n_components < cfg.plan.smax and any(n > 0 for n in cfg.plan.obstacle_counts()):
        # Algorithm 1 enrols up to plan.smax components of the fpca stage's basis, which has fpca.n_components:
        # every scenario with an obstacle would fail on it.
        raise ConfigError(
            f"plan.smax={cfg.plan.smax} exceeds fpca.n_components={cfg.fpca.n_components}: the basis has fewer "
            "components than Algorithm 1 may enrol, so every scenario with an obstacle would fail; lower plan.smax "
            f"or raise fpca.n_components to at least {cfg.plan.smax}"
        )


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The fPCA basis files."""
    folder = _basis_folder(cfg, ctx)
    return [folder / BASIS_FILE, folder / VARIANCE_FILE]


def _basis_tasks(cfg: Config, ctx: RunContext, folder: Path) -> str:
    """The tasks the fpca stage fitted the basis on, by the dataset's names and classes ("" for ``plan.basis``)."""
    if cfg.plan.basis or not (folder / SCORES_FILE).exists():
        return ""
    from pipeline.stages.plan.report import fitted_tasks

    return fitted_tasks(Counter(k.task for k in read_scores(folder).keys), dataset_task_table(ctx.raw_dir))


def run(cfg: Config, ctx: RunContext) -> None:
    """Plan every selected scenario and write the outputs listed in the module docstring."""
    from pipeline.core.motion.trajectory import BasisInterpolant, resolve_window
    from pipeline.stages.plan.experiment import output_times, plan_all, planner_geometry, trajectory_frame
    from pipeline.stages.plan.figures import write_figures
    from pipeline.stages.plan.report import write_report
    from pipeline.stages.plan.scenarios import load_scenarios

    p = cfg.plan
    folder = _basis_folder(cfg, ctx)
    basis = read_basis(folder)
    window = resolve_window(p.window(), basis, p.time_warp)
    interp = BasisInterpolant.from_basis(basis, window, warp=p.time_warp)
    data = load_scenarios(_scenarios_path(cfg))
    geometry = planner_geometry(p, cfg.arm)
    out = plan_folder(ctx.run_dir)  # the run's folder: plan's outputs are what a run shows
    log.info("plan: basis %s (%d components, window [%.3f, %.3f] of its time, %s time map), %d task(s) x %d "
             "obstacle count(s) x %d placement(s) x %d variant(s)", folder, interp.n_components, *window, interp.warp,
             len(p.tasks()), len(p.obstacle_counts()), len(p.placements()), len(p.variants()))
    outcomes = plan_all(p, geometry, np.asarray(cfg.arm.joint_limits_rad, dtype=float), cfg.seed, interp, data)
    rows = [v.row for o in outcomes for v in o.variants]
    results = write_results(rows, out)
    trajectories = trajectories_table([trajectory_frame(o, p, geometry) for o in outcomes])
    write_trajectories(trajectories, out)
    figures = write_figures(out, trajectories.to_pandas()) if p.figures else []
    write_report(out, results.to_pandas(), data.paper, figures=figures,
                 basis_label=f"{folder} (window [{window[0]:.3f}, {window[1]:.3f}] of the basis time, "
                             f"{interp.warp} time map)", basis_tasks=_basis_tasks(cfg, ctx, folder))
    if cfg.rerun.enabled:
        from pipeline.stages.plan.recording import write_scenario_recording

        for o in outcomes:
            if o.free is not None:
                write_scenario_recording(out / "rerun" / f"{o.key}.rrd", o, geometry, output_times(p))
    n_ok = sum(r.status == "ok" for r in rows)
    log.info("plan: %d/%d rows ok; outputs in plan/ of the run folder", n_ok, len(rows))
    _fail_on_unplanned(outcomes, len(rows))


def _fail_on_unplanned(outcomes: list[ScenarioOutcome], n_rows: int) -> None:
    """Raise :class:`StageFailed` summing up the scenarios that could not be planned at all.

    A variant with no trajectory failed before the optimiser ran (bad input: a pose outside the joint ranges,
    an obstacle that holds the arm, a basis smaller than ``plan.smax``, ...), so the run did not do what was
    asked; a planned motion that misses its goal or hits an obstacle is a result of the experiment (its row
    says so) and does not fail the run.
    """
    unplanned = Counter(v.row.message for o in outcomes for v in o.variants if v.trajectory is None)
    if not unplanned:
        return
    n_failed = sum(unplanned.values())
    reasons = "; ".join(f"{n} x {message}" for message, n in unplanned.most_common(3))
    more = f"; and {len(unplanned) - 3} other reason(s)" if len(unplanned) > 3 else ""
    raise StageFailed(f"plan: {n_failed} of {n_rows} scenario row(s) could not be planned: {reasons}{more} "
                      "(results.parquet in plan/ of the run folder lists them)")


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all plan makes."""
