"""The evaluate stage: is a planned motion human-like? Planned motions against held-out human motion.

Reads the identified joints (``identify``) and the calibrated arms
(``calibrate``), cuts each selected trial's human segment, splits the
subjects into folds (``evaluate.folds``: 0 leaves one subject out), and for
every held-out segment generates a motion between the same start and goal
poses over the same duration with each method of ``evaluate.methods``,
learning only from the other subjects (:mod:`pipeline.stages.evaluate.protocol`).
Writes, in ``<run dir>/evaluate/``:

* ``results.parquet`` (one row per trial, method and training grouping) and
  ``trajectories.parquet`` (the sampled motions, ``human`` included): the
  contract :mod:`pipeline.core.artifacts.evaluate`;
* ``report.md`` (median and interquartile range per method, wins, ratios to
  the human floor and the baselines, paired Wilcoxon tests, per task class,
  task and joint, hand path), ``evaluate_trials.png`` (human against the
  methods for a few trials), ``evaluate_rmse.png`` (the RMSE distributions)
  and ``evaluate.rrd`` (human and generated arms side by side);

and ``evaluate_rejected.parquet`` (trials without a usable segment) in its
output folder. The folds run in parallel (``compute.*``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline.config import Config
from pipeline.config.evaluate import HUMAN
from pipeline.core.artifacts import calibration as calibration_artifact
from pipeline.core.artifacts.evaluate import (
    evaluate_folder,
    results_table,
    trajectories_table,
    write_results,
    write_trajectories,
)
from pipeline.core.artifacts.joints import joints_folder, read_joints
from pipeline.core.artifacts.rejections import Rejections
from pipeline.core.artifacts.tasks import configured_task_table, dataset_task_table
from pipeline.core.markers.models import params_geometry
from pipeline.core.runs.context import RunContext, dataset_selection, selection_from_config, selection_settings
from pipeline.core.runs.parallel import map_subjects
from pipeline.core.vocabulary.errors import ConfigError, StageFailed
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskTable
from pipeline.core.vocabulary.trials import TrialKey, trial_bounds
from pipeline.stages import spec_of

if TYPE_CHECKING:  # imported where used: the protocol's imports are heavy
    from pipeline.core.arm.geometry import ArmGeometry
    from pipeline.stages.evaluate.folds import Fold
    from pipeline.stages.evaluate.protocol import FoldOutcome, HumanSegment, ModelSettings, SegmentFeatures

log = logging.getLogger(__name__)
PRODUCER = "evaluate"


def settings(cfg: Config) -> dict[str, Any]:
    """What the evaluation depends on (its output key): evaluate.*, the fpca and plan options it uses, the selection."""
    return {"selection": selection_settings(cfg.dataset, task_table=configured_task_table(cfg)),
            "evaluate": asdict(cfg.evaluate),
            "fpca": {k: v for k, v in asdict(cfg.fpca).items() if k in ("representation", "n_basis", "smoothing")},
            "plan": {"basis_window": cfg.plan.basis_window, "time_warp": cfg.plan.time_warp},
            "hand_length_mm": float(cfg.arm.hand_length_mm), "seed": int(cfg.seed)}


def validate(cfg: Config) -> None:
    """Checks across sections: a fold needs two subjects; the per-fold bases' options must fit evaluate.n_samples."""
    e = cfg.evaluate
    selection = selection_from_config(cfg.dataset, task_table=configured_task_table(cfg))
    n_subjects = len(selection.subjects)
    if n_subjects < 2:
        raise ConfigError(f"evaluate needs at least two subjects to hold one out, the selection has {n_subjects} "
                          "(dataset.subjects minus dataset.exclude_subjects)")
    if e.n_components >= e.n_samples:
        raise ConfigError(f"evaluate.n_components={e.n_components} must be smaller than "
                          f"evaluate.n_samples={e.n_samples}")
    if cfg.fpca.representation == "bspline" and not e.n_components < cfg.fpca.n_basis <= e.n_samples:
        raise ConfigError(f"fpca.n_basis={cfg.fpca.n_basis} must exceed evaluate.n_components={e.n_components} "
                          f"and not exceed evaluate.n_samples={e.n_samples}")


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs evaluate reads: its spec's ``reads`` (the identified joints, the calibration)."""
    return spec_of(__name__).reads


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The identified joints and the calibration table."""
    return [joints_folder(ctx.stage_dir("identify")),
            calibration_artifact.calibration_path(ctx.stage_dir("calibrate"))]


def _trials(table, subjects: set[int], tasks: set[int]):
    """The selected trials of a joints table as :class:`TrialJoints`, in key order."""
    from pipeline.stages.evaluate.protocol import TrialJoints

    keep = pc.and_(pc.is_in(table["subject"], value_set=pa.array(sorted(subjects), type=table["subject"].type)),
                   pc.is_in(table["task"], value_set=pa.array(sorted(tasks), type=table["task"].type)))
    table = table.filter(keep).sort_by([("subject", "ascending"), ("task", "ascending"), ("rep", "ascending"),
                                        ("frame", "ascending")])
    cols = {c: table[c].to_numpy() for c in ("subject", "task", "rep", "frame", "time_s", "ok")}
    q = np.stack([table[f"q{j}"].to_numpy() for j in range(1, 8)], axis=1)
    key = np.stack([cols["subject"], cols["task"], cols["rep"]], axis=1)
    starts, ends = trial_bounds(key)
    return [TrialJoints(TrialKey(*(int(v) for v in key[a])), cols["frame"][a:b], cols["time_s"][a:b], q[a:b],
                        cols["ok"][a:b]) for a, b in zip(starts, ends, strict=True)]


@dataclass(frozen=True)
class _FoldJob:
    """One fold's evaluation: everything :func:`pipeline.stages.evaluate.protocol.evaluate_fold` needs (picklable)."""

    index: int
    fold: Fold
    segments: Sequence[HumanSegment]
    features: SegmentFeatures
    geometries: dict[int, ArmGeometry]
    groupings: Sequence[str]
    settings: ModelSettings
    min_group_trials: int
    keep: frozenset[TrialKey] | None
    tasks: TaskTable = PAPER_TASKS


def _fold_job(job: _FoldJob) -> FoldOutcome:
    """One fold, in a worker, on one BLAS thread.

    The folds already run in parallel, one per core; the fold's matrices (fPCA on ``n_samples``
    points, the priors) are small, and a BLAS thread pool per worker on top only oversubscribes the
    cores, which slows these small solves many times over.
    """
    from threadpoolctl import threadpool_limits

    from pipeline.stages.evaluate.protocol import evaluate_fold

    with threadpool_limits(1):
        return evaluate_fold(job.index, job.fold, job.segments, job.features, job.geometries, job.groupings,
                             job.settings, job.min_group_trials, job.keep, tasks=job.tasks)


def run(cfg: Config, ctx: RunContext) -> None:
    """Evaluate every method on every held-out segment; write the outputs listed in the module docstring."""
    from pipeline.stages.evaluate.folds import fold_parts
    from pipeline.stages.evaluate.protocol import (
        ModelSettings,
        capped_personal_k,
        cut_segments,
        plan_folds,
        segment_features,
    )

    e = cfg.evaluate
    start = time.perf_counter()
    joints_dir = ctx.stage_dir("identify")
    table = read_joints(joints_dir,
                        columns=["subject", "task", "rep", "frame", "time_s", *[f"q{j}" for j in range(1, 8)], "ok"])
    have = sorted({(int(s), int(t))
                   for s, t in zip(table["subject"].to_numpy(), table["task"].to_numpy(), strict=True)})
    selection = dataset_selection(cfg.dataset, ctx.raw_dir, keys=[(s, t, 0) for s, t in have])
    trials = _trials(table, set(selection.subjects), set(selection.tasks))
    del table
    segments, no_segment = cut_segments(trials, e)
    t_read = time.perf_counter() - start
    rejected = Rejections(PRODUCER)
    for key, reason, detail in no_segment:
        rejected.add(key, reason, detail, logger=log)
    rejected.write(ctx.out_dir)
    subjects = sorted({s.key.subject for s in segments})
    if len(subjects) < 2:
        raise StageFailed(f"evaluate: {len(segments)} segment(s) of {len(subjects)} subject(s) in "
                          f"{joints_folder(joints_dir)}; holding a subject out needs at least two subjects with "
                          "segments")
    calibration = calibration_artifact.read_calibration(ctx.stage_dir("calibrate"))
    geometries = {s: params_geometry(calibration[s], cfg.arm.hand_length_mm) for s in subjects if s in calibration}
    model_settings = ModelSettings.from_config(e, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, cfg.seed)
    personal_note = ""
    if "fpca_map_personal" in e.methods:
        personal_k, personal_note = capped_personal_k(segments, model_settings.personal_k)
        model_settings = replace(model_settings, personal_k=personal_k)
        if personal_note:
            log.info("evaluate: %s", personal_note)
    folds = plan_folds(segments, e.folds)
    keep = _kept_trials(segments, e.max_trajectory_trials)
    features = segment_features(segments, model_settings)
    tasks = dataset_task_table(ctx.raw_dir).restricted(selection.tasks)
    keys = [tuple(s.key) for s in segments]
    parts = _parts_per_fold(len(folds), cfg.compute.n_jobs)
    jobs = [_FoldJob(i, part, segments, features, geometries, e.bases(), model_settings, e.min_group_trials, keep,
                     tasks)
            for i, f in enumerate(folds) for part in fold_parts(f, keys, parts)]
    log.info("evaluate: %d segment(s) of %d trial(s) (%s), %d subject(s) in %d fold(s); methods %s; training %s",
             len(segments), len(trials), e.segment, len(subjects), len(folds), ", ".join(e.methods),
             " and ".join(e.bases()))
    t_folds = time.perf_counter()
    rows: list[dict] = []
    motions: list = []
    skipped: list[tuple[TrialKey, str, str]] = []
    for outcome in map_subjects(_fold_job, jobs, cfg.compute, desc="evaluate", count=lambda o: len(o.rows),
                                unit_count="motions"):
        rows.extend(outcome.rows)
        motions.extend(outcome.motions)
        skipped.extend(outcome.skipped)
    skipped.sort()
    for method, first, n_trials in _skip_summary(skipped):
        log.info("evaluate: no %s row for %d trial(s) (the report's \"Not scored\"); first, subject %d task %d "
                 "rep %d: %s", method, n_trials, *first[0], first[2])
    order = {m: i for i, m in enumerate((HUMAN, *e.methods))}
    rows.sort(key=lambda r: (r["subject"], r["task"], r["rep"], order[r["method"]], r["basis"], r["personal_k"] or 0))
    motions.sort(key=lambda m: (m[2], order[m[0]], m[1]))
    t_folds = time.perf_counter() - t_folds
    t_write = time.perf_counter()
    out = evaluate_folder(ctx.run_dir)
    results = results_table(rows)
    write_results(results, out)
    write_trajectories(trajectories_table(motions), out)
    t_write = time.perf_counter() - t_write
    elapsed = time.perf_counter() - start
    log.info("evaluate: read and cut the segments %.1f s, folds %.1f s, wrote the tables %.1f s", t_read, t_folds,
             t_write)

    from pipeline.stages.evaluate.figures import write_distribution_figure, write_figure
    from pipeline.stages.evaluate.report import summary_lines, write_report

    df = results.to_pandas()
    figure = write_figure(out, df, motions, e.figure_trials) if e.figure_trials else None
    distributions = write_distribution_figure(out, df)
    write_report(out, df, dataset=cfg.dataset.name, synthetic=cfg.dataset.source == "synthetic", settings=e,
                 n_rejected=len(rejected), rejected=rejected.counts(), figure=figure, runtime_s=elapsed,
                 skipped=skipped, distributions=distributions, tasks=tasks,
                 notes=[personal_note] if personal_note else [])
    for line in summary_lines(df):
        log.info("evaluate: %s", line)
    if cfg.rerun.enabled:
        from pipeline.stages.evaluate.recording import write_recording

        path = write_recording(ctx.run_dir / "evaluate.rrd", motions, geometries, cfg.rerun.sample_size)
        log.info("evaluate: Rerun recording %s (in the run folder)", path.name)
    n_failed = int((df.status == "failed").sum())
    log.info("evaluate: %d motions scored (%d failed) in %.1f s; outputs in evaluate/ of the run folder",
             len(df) - n_failed, n_failed, elapsed)


def _skip_summary(skipped: Sequence[tuple[TrialKey, str, str]]) -> list[tuple[str, tuple[TrialKey, str, str], int]]:
    """Per method variant without rows: ``(variant, its first skip (key, variant, reason), trial count)``."""
    first: dict[str, tuple[TrialKey, str, str]] = {}
    count: dict[str, int] = {}
    for item in skipped:
        first.setdefault(item[1], item)
        count[item[1]] = count.get(item[1], 0) + 1
    return [(m, first[m], count[m]) for m in first]


def _parts_per_fold(n_folds: int, n_jobs: int) -> int:
    """Parts to split each fold into (:func:`~pipeline.stages.evaluate.folds.fold_parts`): enough for about four
    jobs per worker, so that a few folds on a few workers do not leave one worker idle while another runs the
    last fold. A part builds only the models its tasks use: the per-task ones once in all, the all-tasks one
    once per part. One worker: whole folds. On a cluster (``compute.scheduler_address``) this machine's
    ``compute.n_jobs`` stands in for the workers: their number is the cluster's, known only once jobs run."""
    from joblib import cpu_count

    workers = cpu_count() if n_jobs == -1 else max(int(n_jobs), 1)
    return 1 if workers == 1 else -(-4 * workers // max(n_folds, 1))


def _kept_trials(segments, max_trials: int) -> frozenset[TrialKey] | None:
    """The trials whose motions are kept: all (None), or ``max_trials`` spread evenly over the key order."""
    if max_trials == 0 or max_trials >= len(segments):
        return None
    index = np.unique(np.linspace(0, len(segments) - 1, max_trials).round().astype(int))
    return frozenset(segments[i].key for i in index)


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all evaluate makes."""
