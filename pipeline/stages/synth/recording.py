"""``synth.rrd``: the logged trials under ``synth/<trial>/``.

For a generated dataset: markers, skeleton and true joint angles; for an
imported one: the arm and trunk markers.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.config import Config
from pipeline.core.artifacts.raw import read_manifest, read_subject_trials
from pipeline.core.runs import rrlog
from pipeline.core.runs.context import RunContext, subject_ids, task_ids
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.synth.library import generate_trials, marker_model, task_library


def logged_trials(cfg: Config, keys: list[TrialKey] | None = None) -> list[TrialKey]:
    """The (subject, task, rep) keys the ``rerun`` config group selects from the dataset.

    ``keys``: the trials the dataset holds (an imported one's manifest ``trials``); the full
    grid ``subjects x tasks x reps`` of the generated dataset when not given.
    """
    if keys is None:
        keys = [TrialKey(s, t, r) for s in subject_ids(cfg.dataset.subjects) for t in task_ids(cfg.dataset.tasks)
                for r in range(1, int(cfg.dataset.reps) + 1)]
    return rrlog.select_trials(keys, cfg.rerun.trials, cfg.rerun.sample_size)


def log_recorded(cfg: Config, ctx: RunContext) -> Path | None:
    """Write ``synth.rrd`` for an imported recorded dataset: arm and trunk markers (of trials that exist)."""
    if not cfg.rerun.enabled:
        return None
    manifest = read_manifest(ctx.raw_dir)
    held = [TrialKey(*map(int, k)) for k in manifest["trials"]] if "trials" in manifest else None
    chosen = set(logged_trials(cfg, held))
    n_arm = len(manifest["arm_markers"])
    path = ctx.run_dir / "synth.rrd"
    blueprint = rrlog.trial_blueprint("synth", scene_name="arm and chest markers (mm)")
    with rrlog.recording(path, rrlog.APPLICATION_ID, blueprint=blueprint) as rec:
        offset = 0.0
        for subject in sorted({k[0] for k in chosen}):
            for trial in read_subject_trials(ctx.raw_dir, subject):
                if trial.key in chosen:
                    offset = rrlog.log_trial(
                        rec, rrlog.trial_entity(*trial.key, stage="synth"), offset, trial.time_s,
                        markers_mm={"arm": trial.markers_mm[:, :n_arm], "chest": trial.markers_mm[:, n_arm:]},
                    )
    return path


def log_recording(cfg: Config, ctx: RunContext) -> Path | None:
    """Write ``synth.rrd``: markers, skeleton and true joint angles of the sampled trials."""
    if not cfg.rerun.enabled:
        return None
    chosen = logged_trials(cfg)
    library, model = task_library(cfg), marker_model(cfg)
    by_subject: dict[int, list[tuple[int, int]]] = {}
    for s, t, r in chosen:
        by_subject.setdefault(s, []).append((t, r))
    path = ctx.run_dir / "synth.rrd"
    generated = [trial for subject, pairs in sorted(by_subject.items())
                 for trial in generate_trials(cfg, subject, pairs, library, model)]
    entities = [rrlog.trial_entity(t.subject, t.task, t.rep, stage="synth") for t in generated]
    first = (float(generated[0].time_s[0]), float(generated[0].time_s[-1])) if generated else None
    blueprint = rrlog.trial_blueprint("synth", trials=entities, panels={"true joint angles (rad)": "joints_true"},
                                      first_span_s=first)
    with rrlog.recording(path, rrlog.APPLICATION_ID, blueprint=blueprint) as rec:
        offset = 0.0
        for trial, entity in zip(generated, entities, strict=True):
            offset = rrlog.log_trial(
                rec, entity, offset, trial.time_s,
                markers_mm={"arm": trial.markers_mm[:, : model.n_markers],
                            "chest": trial.markers_mm[:, model.n_markers:]},
                skeleton_mm={"skeleton": trial.arm_points_lab_mm},
                series={"joints_true": (trial.q_rad, JOINT_COLUMNS)},
            )
    return path


