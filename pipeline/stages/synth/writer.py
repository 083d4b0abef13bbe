"""Writing the raw dataset (:mod:`pipeline.core.artifacts.raw`): generated, or imported from recordings."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.config import Config
from pipeline.config.dataset import Source
from pipeline.core.artifacts.raw import (
    FORMAT, MANIFEST, MARKERS, MARKERS_FILE, STATIC_FILE, SUBJECT_PARAMS, TRUTH_DIR, TRUTH_JOINTS,
    TRUTH_JOINTS_FILE, TRUTH_SUBJECTS_FILE, markers_table, truth_joints_table,
)
from pipeline.core.context import subject_ids, task_ids
from pipeline.core.errors import ConfigError
from pipeline.core.io import atomic_path, parquet_sink, write_json, write_table, write_tables
from pipeline.core.parallel import map_local
from pipeline.core.markers import CHEST_MARKER_NAMES, PARAM_NAMES
from pipeline.core.trials import TrialKey
from pipeline.stages.synth import ue_adl
from pipeline.stages.synth.recordings import RecordedTrial, read_recording
from pipeline.stages.synth.library import _generate, marker_model, recorded_dir, task_library

log = logging.getLogger(__name__)


def dataset_settings(cfg: Config) -> dict[str, Any]:
    """Everything that determines the dataset's bytes (compared against the manifest)."""
    if cfg.dataset.source == Source.ue_adl:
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
        "synth": dataclasses.asdict(cfg.synth),
        "hand_length_mm": float(cfg.arm.hand_length_mm),
        "joint_limits_rad": [list(map(float, r)) for r in cfg.arm.joint_limits_rad],
    }


def json_roundtrip(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists, etc.)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def duration_summary(durations_s: np.ndarray) -> dict[str, float]:
    """Shortest, median and longest trial duration (s), for the manifest."""
    return {"min": float(durations_s.min()), "median": float(np.median(durations_s)), "max": float(durations_s.max())}


def dataset_manifest(cfg: Config, *, source: str, rate_hz: float, marker_model: str, arm_markers: list[str],
                     chest_markers: list[str], n_trials: int, n_frames: int, durations_s: list[float],
                     **extra: Any) -> dict[str, Any]:
    """The raw dataset's ``manifest.json``: what it holds and the settings that made it."""
    return {
        "format": FORMAT, "name": cfg.dataset.name, "source": source,
        "subjects": subject_ids(cfg.dataset.subjects), "tasks": task_ids(cfg.dataset.tasks),
        "reps": int(cfg.dataset.reps), "rate_hz": rate_hz, "marker_model": marker_model,
        "arm_markers": arm_markers, "chest_markers": chest_markers, "n_trials": n_trials, "n_frames": n_frames,
        "duration_s": duration_summary(np.array(durations_s)), "settings": json_roundtrip(dataset_settings(cfg)),
        **extra,
    }


@dataclasses.dataclass(frozen=True)
class SubjectTables:
    """One generated subject as the rows the dataset's files take (what a worker sends back).

    Attributes
    ----------
    subject : int
    params : array, shape (14,)
        True ``p_G``.
    markers : pa.Table
        Its rows of ``markers.parquet`` (schema ``MARKERS``).
    truth : pa.Table
        Its rows of ``truth/joints.parquet`` (schema ``TRUTH_JOINTS``).
    durations_s : list of float
        Duration of each trial (s).
    """

    subject: int
    params: np.ndarray
    markers: pa.Table
    truth: pa.Table
    durations_s: list[float]

    @property
    def n_trials(self) -> int:
        return len(self.durations_s)


def _subject_tables(cfg: Config, subject: int, library: Any, model: Any, names: tuple[str, ...]) -> SubjectTables:
    """Worker: generate one subject and turn it into its table rows (float32 markers: a quarter of the arrays' size)."""
    result = _generate(cfg, subject, library, model)
    keys = [t.key for t in result.trials]
    times = [t.time_s for t in result.trials]
    return SubjectTables(
        subject=result.subject, params=result.params,
        markers=markers_table(keys, times, [t.markers_mm for t in result.trials], names),
        truth=truth_joints_table(keys, times, [t.q_rad for t in result.trials]),
        durations_s=[float(t[-1]) for t in times],
    )


def write_dataset(cfg: Config, raw_dir: Path) -> dict[str, Any]:
    """Generate every subject and write the dataset folder atomically; returns the manifest.

    Subjects are generated in worker processes (:func:`~pipeline.core.parallel.map_local`)
    and streamed, in id order, into ``markers.parquet`` and ``truth/joints.parquet``
    as they arrive: only the few subjects in flight are in memory, whatever the
    subject count.
    """
    library = task_library(cfg)
    model = marker_model(cfg)
    names = tuple(model.marker_names) + CHEST_MARKER_NAMES
    subjects = subject_ids(cfg.dataset.subjects)
    n_jobs = int(cfg.compute.n_jobs)
    n_trials = n_frames = 0
    durations_s: list[float] = []
    params_rows: list[np.ndarray] = []

    with atomic_path(raw_dir) as tmp:
        tmp.mkdir(parents=True)
        with parquet_sink(tmp / MARKERS_FILE, MARKERS) as markers, \
                parquet_sink(tmp / TRUTH_DIR / TRUTH_JOINTS_FILE, TRUTH_JOINTS) as truth:
            for result in map_local(_subject_tables, [(cfg, s, library, model, names) for s in subjects], n_jobs):
                markers.write(result.markers)
                truth.write(result.truth)
                params_rows.append(result.params)
                n_trials += result.n_trials
                n_frames += result.truth.num_rows
                durations_s.extend(result.durations_s)
                log.info("synth: subject %d generated (%d trials)", result.subject, result.n_trials)
                del result
        params = np.array(params_rows)
        subject_table = pa.table(
            {"subject": np.array(subjects, dtype=np.int16), **{p: params[:, i] for i, p in enumerate(PARAM_NAMES)}},
            schema=SUBJECT_PARAMS,
        )
        write_table(subject_table, tmp / TRUTH_DIR / TRUTH_SUBJECTS_FILE)
        manifest = dataset_manifest(
            cfg, source="synthetic", rate_hz=float(cfg.synth.rate_hz), marker_model="rigid_support",
            arm_markers=list(model.marker_names), chest_markers=list(CHEST_MARKER_NAMES), n_trials=n_trials,
            n_frames=n_frames, durations_s=durations_s,
        )
        write_json(manifest, tmp / MANIFEST)
    return manifest


def _recorded_table(key: TrialKey, trial: RecordedTrial, names: tuple[str, ...]) -> pa.Table:
    """One recorded trial's markers ``names`` as long-format rows (frames at the trial's rate from t = 0)."""
    markers = trial.select(names)
    return markers_table([key], [np.arange(markers.shape[0]) / trial.rate_hz], [markers], names)


def write_recorded_dataset(cfg: Config, raw_dir: Path) -> dict[str, Any]:
    """Import the selected UE-ADL right-arm trials (and static trials) atomically; returns the manifest."""
    folder = recorded_dir(cfg)
    subjects, tasks = subject_ids(cfg.dataset.subjects), task_ids(cfg.dataset.tasks)
    files = ue_adl.check_selection(folder, subjects, tasks, int(cfg.dataset.reps))
    names = ue_adl.ARM_MARKERS + ue_adl.TRUNK_MARKERS
    static_names = names + ue_adl.LANDMARKS
    stats = {"n_frames": 0, "durations_s": [], "rate_hz": set()}

    def trial_tables():
        for (s, t, r), path in files.items():
            trial = read_recording(path)
            stats["n_frames"] += trial.markers_mm.shape[0]
            stats["durations_s"].append((trial.markers_mm.shape[0] - 1) / trial.rate_hz)
            stats["rate_hz"].add(trial.rate_hz)
            yield _recorded_table((s, t, r), trial, names)

    def static_tables():
        for s in subjects:
            trial = read_recording(ue_adl.static_file(folder, s))
            yield _recorded_table((s, 0, 0), trial, static_names)

    with atomic_path(raw_dir) as tmp:
        tmp.mkdir(parents=True)
        write_tables(trial_tables(), tmp / MARKERS_FILE, MARKERS)
        write_tables(static_tables(), tmp / STATIC_FILE, MARKERS)
        if len(stats["rate_hz"]) != 1:
            raise ConfigError(f"{folder}: trials have different frame rates {sorted(stats['rate_hz'])}")
        manifest = dataset_manifest(
            cfg, source="ue_adl", rate_hz=stats["rate_hz"].pop(), marker_model=ue_adl.MARKER_MODEL,
            arm_markers=list(ue_adl.ARM_MARKERS), chest_markers=list(ue_adl.TRUNK_MARKERS), n_trials=len(files),
            n_frames=stats["n_frames"], durations_s=stats["durations_s"], static_markers=list(static_names),
            task_labels={str(t): d for t, d in ue_adl.TASK_MAP.values() if t in tasks},
        )
        write_json(manifest, tmp / MANIFEST)
    return manifest


