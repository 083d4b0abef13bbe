"""The synth stage: the synthetic Phase-Space marker dataset (the embedded default).

``python -m pipeline +stage=synth`` writes ``data/raw/<dataset.name>/`` (see
:mod:`pipeline.core.rawdata` for the layout): 16 arm markers (6 upper arm,
6 forearm, 4 hand rigid supports) and 4 chest-plate markers per frame, in the
lab frame, in mm, at 100 Hz, with noise and occlusion gaps; the true joint
angles and each subject's 14 parameters go to ``truth/``.

Re-running with the same settings finds the dataset up to date and keeps it;
other settings under the same name stop at start-up unless
``dataset.overwrite=true``.

With ``dataset=ue_adl`` (``dataset.source=ue_adl``) the stage imports the
recorded UE-ADL Vicon trials instead (:mod:`pipeline.stages.synth.ue_adl`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from joblib import Parallel, delayed
from omegaconf import OmegaConf

from pipeline.config.synth import SynthConfig
from pipeline.core import rrlog
from pipeline.core.context import RunContext, subject_ids, task_ids
from pipeline.core.errors import ConfigError
from pipeline.core.io import atomic_path, write_json, write_table, write_tables
from pipeline.core.markers import CHEST_MARKER_NAMES, PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.rawdata import FORMAT, MANIFEST, MARKERS_FILE, STATIC_FILE, TRUTH_DIR, read_json
from pipeline.core.schemas import JOINT_COLUMNS, MARKERS, SUBJECT_PARAMS, TRUTH_JOINTS
from pipeline.stages.synth.generate import SyntheticSubject, generate_subject, marker_table, truth_joint_table
from pipeline.stages.synth import ue_adl
from pipeline.stages.synth.scripts import TaskLibrary, load_task_library

log = logging.getLogger(__name__)
SUPPORTED_SOURCES = ("synthetic", "ue_adl")


def _synth_config(cfg: Any) -> SynthConfig:
    return OmegaConf.to_object(cfg.synth) if OmegaConf.is_config(cfg.synth) else cfg.synth


def _root(cfg: Any) -> Path:
    return Path(cfg.paths.root).expanduser().resolve()


def task_library(cfg: Any) -> TaskLibrary:
    root = _root(cfg)
    motion = cfg.synth.motion
    return load_task_library(
        root / motion.scripts_file, root / motion.key_poses_file, np.asarray(cfg.arm.joint_limits_rad, dtype=float)
    )


def recorded_dir(cfg: Any) -> Path:
    """Folder of the recorded UE-ADL data (``dataset.recorded_dir`` or under ``paths.shared``)."""
    if cfg.dataset.recorded_dir:
        path = Path(cfg.dataset.recorded_dir).expanduser()
        return path if path.is_absolute() else _root(cfg) / path
    return RunContext.from_config(cfg, ".").shared_dir / "data" / "ue_adl"


def dataset_settings(cfg: Any) -> dict[str, Any]:
    """Everything that determines the dataset's bytes (compared against the manifest)."""
    if cfg.dataset.source == "ue_adl":
        files = ue_adl.check_selection(recorded_dir(cfg), subject_ids(cfg.dataset.subjects),
                                       task_ids(cfg.dataset.tasks), int(cfg.dataset.reps))
        return {
            "format": FORMAT,
            "source": "ue_adl",
            "subjects": subject_ids(cfg.dataset.subjects),
            "tasks": task_ids(cfg.dataset.tasks),
            "reps": int(cfg.dataset.reps),
            "files": {p.name: p.stat().st_size for p in files.values()},
        }
    return {
        "format": FORMAT,
        "source": cfg.dataset.source,
        "subjects": subject_ids(cfg.dataset.subjects),
        "tasks": task_ids(cfg.dataset.tasks),
        "reps": int(cfg.dataset.reps),
        "seed": int(cfg.dataset.seed),
        "synth": dataclasses.asdict(_synth_config(cfg)),
        "hand_length_mm": float(cfg.arm.hand_length_mm),
        "joint_limits_rad": [list(map(float, r)) for r in cfg.arm.joint_limits_rad],
    }


def _check_numbers(cfg: Any) -> None:
    s = cfg.synth
    checks = [
        ("synth.noise_mm", s.noise_mm >= 0, "must be >= 0"),
        ("synth.rate_hz", s.rate_hz > 0, "must be > 0"),
        ("dataset.reps", cfg.dataset.reps >= 1, "must be >= 1"),
        ("synth.occlusion.*_rate_per_s",
         min(s.occlusion.arm_rate_per_s, s.occlusion.hand_rate_per_s, s.occlusion.chest_rate_per_s,
             s.occlusion.support_gap_rate_per_s) >= 0, "must be >= 0"),
        ("synth.occlusion.mean_gap_s", s.occlusion.mean_gap_s > 0 and s.occlusion.max_gap_s > 0, "must be > 0"),
        ("synth.motion.duration_range_s",
         len(s.motion.duration_range_s) == 2 and 0 < s.motion.duration_range_s[0] < s.motion.duration_range_s[1],
         "must be [low, high] with 0 < low < high"),
        ("synth.motion.rest_s", len(s.motion.rest_s) == 2 and 0 <= s.motion.rest_s[0] <= s.motion.rest_s[1],
         "must be [low, high] with 0 <= low <= high"),
        ("synth.noise/sd values", min(s.motion.pose_sd_subject_rad, s.motion.pose_sd_rep_rad,
                                      s.motion.speed_sd_subject, s.motion.speed_sd_rep, s.motion.phase_sd) >= 0,
         "standard deviations must be >= 0"),
    ]
    for key, ok, what in checks:
        if not ok:
            raise ConfigError(f"{key} {what}")


def validate(cfg: Any) -> None:
    """Check the dataset selection, the generator's options and the scripts at start-up."""
    if cfg.dataset.source not in SUPPORTED_SOURCES:
        raise ConfigError(
            f"dataset.source={cfg.dataset.source!r}: the synth stage generates {SUPPORTED_SOURCES}"
        )
    subjects = subject_ids(cfg.dataset.subjects)
    tasks = task_ids(cfg.dataset.tasks)
    _check_numbers(cfg)
    if cfg.dataset.source == "ue_adl":
        ue_adl.check_selection(recorded_dir(cfg), subjects, tasks, int(cfg.dataset.reps))
    else:
        library = task_library(cfg)
        unscripted = [t for t in tasks if t not in library.scripts]
        if unscripted:
            raise ConfigError(f"{cfg.synth.motion.scripts_file} has no script for task(s) {unscripted}")
    raw_dir = RunContext.from_config(cfg, ".").raw_dir
    manifest = raw_dir / MANIFEST
    if manifest.exists() and not cfg.dataset.overwrite:
        existing = read_json(manifest).get("settings")
        if existing != json_roundtrip(dataset_settings(cfg)):
            raise ConfigError(
                f"{raw_dir} already holds a different dataset named {cfg.dataset.name!r} "
                "(other subjects, tasks, seed or generator settings); choose another dataset.name "
                "or set dataset.overwrite=true to replace it"
            )
    elif raw_dir.exists() and any(raw_dir.iterdir()) and not manifest.exists() and not cfg.dataset.overwrite:
        raise ConfigError(f"{raw_dir} exists but holds no dataset manifest; remove it or set dataset.overwrite=true")


def json_roundtrip(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists, etc.)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The synth stage reads only its config and scripts."""
    return []


def _generate(cfg: Any, subject: int, library: TaskLibrary, model: RigidSupportMarkerModel) -> SyntheticSubject:
    return generate_subject(
        subject, task_ids(cfg.dataset.tasks), int(cfg.dataset.reps), int(cfg.dataset.seed), library,
        _synth_config(cfg), model, np.asarray(cfg.arm.joint_limits_rad, dtype=float),
    )


def marker_model(cfg: Any) -> RigidSupportMarkerModel:
    """The Phase-Space rigid-support marker model used to generate markers."""
    return RigidSupportMarkerModel(hand_length_mm=float(cfg.arm.hand_length_mm))


def duration_summary(durations_s: np.ndarray) -> dict[str, float]:
    """Shortest, median and longest trial duration (s), for the manifest."""
    return {"min": float(durations_s.min()), "median": float(np.median(durations_s)), "max": float(durations_s.max())}


def write_dataset(cfg: Any, raw_dir: Path) -> dict[str, Any]:
    """Generate every subject and write the dataset folder atomically; returns the manifest."""
    library = task_library(cfg)
    model = marker_model(cfg)
    names = tuple(model.marker_names) + CHEST_MARKER_NAMES
    subjects = subject_ids(cfg.dataset.subjects)
    n_jobs = int(cfg.compute.n_jobs)
    stats = {"n_trials": 0, "n_frames": 0, "durations_s": []}
    params_rows: list[np.ndarray] = []
    truth_tables: list[pa.Table] = []

    def marker_tables():
        results = Parallel(n_jobs=n_jobs, return_as="generator")(
            delayed(_generate)(cfg, s, library, model) for s in subjects
        )
        for result in results:
            params_rows.append(result.params)
            truth_tables.append(truth_joint_table(result.trials))
            stats["n_trials"] += len(result.trials)
            stats["n_frames"] += sum(t.time_s.size for t in result.trials)
            stats["durations_s"].extend(float(t.time_s[-1]) for t in result.trials)
            log.info("synth: subject %d generated (%d trials)", result.subject, len(result.trials))
            yield marker_table(result.trials, names)

    with atomic_path(raw_dir) as tmp:
        tmp.mkdir(parents=True)
        write_tables(marker_tables(), tmp / MARKERS_FILE, MARKERS)
        write_tables(truth_tables, tmp / TRUTH_DIR / "joints.parquet", TRUTH_JOINTS)
        params = np.array(params_rows)
        subject_table = pa.table(
            {"subject": np.array(subjects, dtype=np.int16), **{p: params[:, i] for i, p in enumerate(PARAM_NAMES)}},
            schema=SUBJECT_PARAMS,
        )
        write_table(subject_table, tmp / TRUTH_DIR / "subjects.parquet")
        durations = np.array(stats["durations_s"])
        manifest = {
            "format": FORMAT,
            "name": cfg.dataset.name,
            "source": "synthetic",
            "subjects": subjects,
            "tasks": task_ids(cfg.dataset.tasks),
            "reps": int(cfg.dataset.reps),
            "rate_hz": float(cfg.synth.rate_hz),
            "marker_model": "rigid_support",
            "arm_markers": list(model.marker_names),
            "chest_markers": list(CHEST_MARKER_NAMES),
            "n_trials": stats["n_trials"],
            "n_frames": stats["n_frames"],
            "duration_s": duration_summary(durations),
            "settings": json_roundtrip(dataset_settings(cfg)),
        }
        write_json(manifest, tmp / MANIFEST)
    return manifest


def write_recorded_dataset(cfg: Any, raw_dir: Path) -> dict[str, Any]:
    """Import the selected UE-ADL right-arm trials (and static trials) atomically; returns the manifest."""
    folder = recorded_dir(cfg)
    subjects, tasks = subject_ids(cfg.dataset.subjects), task_ids(cfg.dataset.tasks)
    files = ue_adl.check_selection(folder, subjects, tasks, int(cfg.dataset.reps))
    names = ue_adl.ARM_MARKERS + ue_adl.TRUNK_MARKERS
    static_names = names + ue_adl.LANDMARKS
    stats = {"n_frames": 0, "durations_s": [], "rate_hz": set()}

    def trial_tables():
        for (s, t, r), path in files.items():
            trial = ue_adl.read_vicon_trajectories(path)
            stats["n_frames"] += trial.markers_mm.shape[0]
            stats["durations_s"].append((trial.markers_mm.shape[0] - 1) / trial.rate_hz)
            stats["rate_hz"].add(trial.rate_hz)
            yield ue_adl.trial_table(s, t, r, trial, names)

    def static_tables():
        for s in subjects:
            trial = ue_adl.read_vicon_trajectories(ue_adl.static_file(folder, s))
            yield ue_adl.trial_table(s, 0, 0, trial, static_names)

    with atomic_path(raw_dir) as tmp:
        tmp.mkdir(parents=True)
        write_tables(trial_tables(), tmp / MARKERS_FILE, MARKERS)
        write_tables(static_tables(), tmp / STATIC_FILE, MARKERS)
        if len(stats["rate_hz"]) != 1:
            raise ConfigError(f"{folder}: trials have different frame rates {sorted(stats['rate_hz'])}")
        durations = np.array(stats["durations_s"])
        manifest = {
            "format": FORMAT,
            "name": cfg.dataset.name,
            "source": "ue_adl",
            "subjects": subjects,
            "tasks": tasks,
            "reps": int(cfg.dataset.reps),
            "rate_hz": stats["rate_hz"].pop(),
            "marker_model": ue_adl.MARKER_MODEL,
            "arm_markers": list(ue_adl.ARM_MARKERS),
            "chest_markers": list(ue_adl.TRUNK_MARKERS),
            "static_markers": list(static_names),
            "task_labels": {str(t): d for t, d in ue_adl.TASK_MAP.values() if t in tasks},
            "n_trials": len(files),
            "n_frames": stats["n_frames"],
            "duration_s": duration_summary(durations),
            "settings": json_roundtrip(dataset_settings(cfg)),
        }
        write_json(manifest, tmp / MANIFEST)
    return manifest


def logged_trials(cfg: Any) -> list[tuple[int, int, int]]:
    """The (subject, task, rep) keys the ``rerun`` config group selects from the dataset."""
    keys = [(s, t, r) for s in subject_ids(cfg.dataset.subjects) for t in task_ids(cfg.dataset.tasks)
            for r in range(1, int(cfg.dataset.reps) + 1)]
    return rrlog.select_trials(keys, cfg.rerun.trials, cfg.rerun.sample_size)


def log_recorded(cfg: Any, ctx: RunContext) -> Path | None:
    """Write ``synth.rrd`` for an imported recorded dataset: arm and trunk markers."""
    if not cfg.rerun.enabled:
        return None
    from pipeline.core.rawdata import read_subject_trials

    chosen = set(logged_trials(cfg))
    n_arm = len(ue_adl.ARM_MARKERS)
    path = ctx.run_dir / "synth.rrd"
    with rrlog.recording(path, "pipeline/synth", blueprint=rrlog.trial_blueprint()) as rec:
        offset = 0.0
        for subject in sorted({k[0] for k in chosen}):
            for trial in read_subject_trials(ctx.raw_dir, subject):
                if trial.key in chosen:
                    offset = rrlog.log_trial(
                        rec, rrlog.trial_entity(*trial.key), offset, trial.time_s,
                        markers_mm={"arm": trial.markers_mm[:, :n_arm], "chest": trial.markers_mm[:, n_arm:]},
                    )
    return path


def log_recording(cfg: Any, ctx: RunContext) -> Path | None:
    """Write ``synth.rrd``: markers, skeleton and true joint angles of the sampled trials."""
    if not cfg.rerun.enabled:
        return None
    chosen = logged_trials(cfg)
    library, model = task_library(cfg), marker_model(cfg)
    by_subject: dict[int, list[tuple[int, int]]] = {}
    for s, t, r in chosen:
        by_subject.setdefault(s, []).append((t, r))
    path = ctx.run_dir / "synth.rrd"
    with rrlog.recording(path, "pipeline/synth", blueprint=rrlog.trial_blueprint()) as rec:
        offset = 0.0
        for subject, pairs in sorted(by_subject.items()):
            generated = generate_trials(cfg, subject, pairs, library, model)
            for trial in generated:
                offset = rrlog.log_trial(
                    rec, rrlog.trial_entity(trial.subject, trial.task, trial.rep), offset, trial.time_s,
                    markers_mm={"arm": trial.markers_mm[:, : model.n_markers],
                                "chest": trial.markers_mm[:, model.n_markers:]},
                    skeleton_mm={"skeleton": trial.arm_points_lab_mm},
                    series={"joints_true": (trial.q_rad, JOINT_COLUMNS)},
                )
    return path


def generate_trials(cfg: Any, subject: int, pairs: list[tuple[int, int]], library: TaskLibrary,
                     model: RigidSupportMarkerModel):
    """Regenerate only some trials of a subject (deterministic: same bytes as the full run)."""
    full = generate_subject(
        subject, sorted({t for t, _ in pairs}), max(r for _, r in pairs), int(cfg.dataset.seed), library,
        _synth_config(cfg), model, np.asarray(cfg.arm.joint_limits_rad, dtype=float),
    )
    wanted = set(pairs)
    return [t for t in full.trials if (t.task, t.rep) in wanted]


def run(cfg: Any, ctx: RunContext) -> None:
    """Generate (or find up to date) the dataset, then log the sampled trials to Rerun."""
    manifest_path = ctx.raw_dir / MANIFEST
    settings = json_roundtrip(dataset_settings(cfg))
    if manifest_path.exists() and read_json(manifest_path).get("settings") == settings:
        log.info("synth: %s is up to date (same settings); not regenerated", ctx.raw_dir)
    else:
        start = time.perf_counter()
        writer = write_recorded_dataset if cfg.dataset.source == "ue_adl" else write_dataset
        manifest = writer(cfg, ctx.raw_dir)
        log.info(
            "synth: wrote %d trials, %d frames to %s in %.1f s",
            manifest["n_trials"], manifest["n_frames"], ctx.raw_dir, time.perf_counter() - start,
        )
    path = log_recorded(cfg, ctx) if cfg.dataset.source == "ue_adl" else log_recording(cfg, ctx)
    if path is not None:
        log.info("synth: Rerun recording %s", path)
