"""Writing the raw dataset (:mod:`pipeline.core.artifacts.raw`).

The dataset is generated or imported from recordings; a generated one can be
exported as C3D files.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.config import Config
from pipeline.config.dataset import Source
from pipeline.core.artifacts.raw import (
    FORMAT,
    MANIFEST,
    MARKERS,
    MARKERS_FILE,
    STATIC_FILE,
    SUBJECT_PARAMS,
    TRUTH_DIR,
    TRUTH_JOINTS,
    TRUTH_JOINTS_FILE,
    TRUTH_SUBJECTS_FILE,
    markers_table,
    read_manifest,
    read_subject_trials,
    truth_joints_table,
    write_file_manifests,
)
from pipeline.core.artifacts.tasks import TASK_TABLE
from pipeline.core.io.files import atomic_path, parquet_sink, write_json, write_table, write_tables
from pipeline.core.markers.lab_axes import default_forward, to_project_frame
from pipeline.core.markers.models import CHEST_MARKER_NAMES, PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.runs.context import subject_ids, task_ids
from pipeline.core.runs.parallel import map_local
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.stages.synth import importer
from pipeline.stages.synth.formats import RecordedTrial, read_recording, write_c3d, write_trc
from pipeline.stages.synth.library import (
    _generate,
    marker_model,
    markerset,
    recorded_dir,
    task_files_sha256,
    task_library,
)
from pipeline.stages.synth.scripts import TaskLibrary

log = logging.getLogger(__name__)


def file_fingerprint(path: Path) -> dict[str, Any]:
    """A recorded file's size (bytes) and SHA-256 of its content: a changed recording changes the dataset's key."""
    with open(path, "rb") as handle:
        digest = hashlib.file_digest(handle, "sha256").hexdigest()
    return {"bytes": path.stat().st_size, "sha256": digest}


def dataset_settings(cfg: Config) -> dict[str, Any]:
    """Everything that determines the dataset's bytes (the synth stage's settings, in its key and manifest).

    For recorded data: the selection, the marker set (its parsed content) and
    each selected file's path under ``dataset.recorded_dir``, size and content
    hash (:func:`file_fingerprint`), so an edited or replaced recording gives
    another key; where the folder is does not matter.
    """
    if cfg.dataset.source == Source.recorded:
        folder, mset = recorded_dir(cfg), markerset(cfg)
        selection = recorded_selection(cfg, folder, mset)
        files = [*selection.trials.values(), *selection.statics.values()]
        # The window's length shapes static.parquet when the cluster model is built from the trials.
        window = {"still_window_s": float(cfg.dataset.posture.window_s)} if importer.posture_from_trials(mset) else {}
        settings: dict[str, Any] = {
            "format": FORMAT,
            "source": "recorded",
            "subjects": subject_ids(cfg.dataset.subjects),
            "tasks": task_ids(cfg.dataset.tasks),
            "reps": int(cfg.dataset.reps),
            "marker_set": mset.to_dict(),
            "files": {p.relative_to(folder).as_posix(): file_fingerprint(p) for p in files},
            **window,
        }
        if cfg.dataset.trials:  # named trials: no missing ones to report, so another manifest than the filters'
            settings["trials"] = sorted([int(v) for v in k] for k in cfg.dataset.trials)
        return settings
    synth = dataclasses.asdict(cfg.synth)
    del synth["export"]  # an export is made from the dataset; it does not change it
    return {
        "format": FORMAT,
        "source": cfg.dataset.source,
        "subjects": subject_ids(cfg.dataset.subjects),
        "tasks": task_ids(cfg.dataset.tasks),
        "reps": int(cfg.dataset.reps),
        "seed": int(cfg.dataset.seed),
        "synth": synth,
        # synth.motion.* names the files; their content shapes the motions.
        "task_files_sha256": task_files_sha256(cfg),
        "hand_length_mm": float(cfg.arm.hand_length_mm),
        "joint_limits_rad": [list(map(float, r)) for r in cfg.arm.joint_limits_rad],
    }


def recorded_selection(cfg: Config, folder: Path, mset) -> importer.RecordedSelection:
    """The recordings the selection imports (ConfigError naming what the folder or the marker set lacks)."""
    named = [(int(s), int(t), int(r)) for s, t, r in cfg.dataset.trials]
    return importer.check_selection(folder, mset, subject_ids(cfg.dataset.subjects), task_ids(cfg.dataset.tasks),
                                    int(cfg.dataset.reps), named)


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


@dataclasses.dataclass(frozen=True)
class _SubjectJob:
    """One subject's generation: everything :func:`_subject_tables` needs (picklable).

    Attributes
    ----------
    cfg : Config
    subject : int
    library : TaskLibrary
        The key poses and task scripts (:func:`pipeline.stages.synth.library.task_library`).
    model : RigidSupportMarkerModel
        The marker model the arm markers are predicted with.
    names : tuple of str
        The marker columns: the model's arm markers, then the chest plate's.
    """

    cfg: Config
    subject: int
    library: TaskLibrary
    model: RigidSupportMarkerModel
    names: tuple[str, ...]


def _subject_tables(job: _SubjectJob) -> SubjectTables:
    """Worker: generate one subject and turn it into its table rows (float32 markers: a quarter of the arrays' size)."""
    result = _generate(job.cfg, job.subject, job.library, job.model)
    keys = [t.key for t in result.trials]
    times = [t.time_s for t in result.trials]
    return SubjectTables(
        subject=result.subject, params=result.params,
        markers=markers_table(keys, times, [t.markers_mm for t in result.trials], job.names),
        truth=truth_joints_table(keys, times, [t.q_rad for t in result.trials]),
        durations_s=[float(t[-1]) for t in times],
    )


def write_dataset(cfg: Config, folder: Path) -> dict[str, Any]:
    """Generate every subject and write the dataset into ``folder``; returns the manifest.

    ``folder`` is the temporary folder of the dataset's key (the runner renames
    it into place when whole), created if absent; each file in it is written
    atomically. Subjects are generated in worker processes
    (:func:`~pipeline.core.runs.parallel.map_local`) and streamed, in id order, into
    ``markers.parquet`` and ``truth/joints.parquet`` as they arrive: only the few
    subjects in flight are in memory, whatever the subject count.
    """
    library = task_library(cfg)
    model = marker_model(cfg)
    names = tuple(model.marker_names) + CHEST_MARKER_NAMES
    subjects = subject_ids(cfg.dataset.subjects)
    n_jobs = int(cfg.compute.n_jobs)
    n_trials = n_frames = 0
    durations_s: list[float] = []
    params_rows: list[np.ndarray] = []

    folder.mkdir(parents=True, exist_ok=True)
    with parquet_sink(folder / MARKERS_FILE, MARKERS) as markers, \
            parquet_sink(folder / TRUTH_DIR / TRUTH_JOINTS_FILE, TRUTH_JOINTS) as truth:
        jobs = [(_SubjectJob(cfg, s, library, model, names),) for s in subjects]  # map_local calls fn(*args)
        for result in map_local(_subject_tables, jobs, n_jobs):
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
    write_table(subject_table, folder / TRUTH_DIR / TRUTH_SUBJECTS_FILE)
    manifest = dataset_manifest(
        cfg, source="synthetic", rate_hz=float(cfg.synth.rate_hz), marker_model="rigid_support",
        arm_markers=list(model.marker_names), chest_markers=list(CHEST_MARKER_NAMES), n_trials=n_trials,
        n_frames=n_frames, durations_s=durations_s,
    )
    write_file_manifests(folder)
    write_json(manifest, folder / MANIFEST)
    return manifest


def _recorded_table(key: tuple[int, int, int], trial: RecordedTrial, names: tuple[str, ...]) -> pa.Table:
    """One recorded trial's markers ``names`` as long-format rows (frames at the trial's rate from t = 0)."""
    markers = trial.select(names)
    return markers_table([key], [np.arange(markers.shape[0]) / trial.rate_hz], [markers], names)


def _project_frame(trial: RecordedTrial, rotation: np.ndarray) -> RecordedTrial:
    """A recorded trial turned from the lab's frame into the project's (the marker set's ``lab``)."""
    return dataclasses.replace(trial, markers_mm=to_project_frame(trial.markers_mm, rotation))


def _mean_posture(markers_mm: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Each marker's mean position (3,) over a posture's frames (n, len(names), 3), occluded samples left out
    (NaN for a marker never seen: the lab-axis check then names the trunk markers)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "mean of empty slice" for a marker never seen
        return {n: np.nanmean(markers_mm[:, i], axis=0) for i, n in enumerate(names)}


def write_recorded_dataset(cfg: Config, out: Path) -> dict[str, Any]:
    """Import the selected trials (and static trials) of ``dataset.recorded_dir`` into ``out``; returns the manifest.

    ``out`` is the temporary folder of the dataset's key, as for :func:`write_dataset`.

    The marker-set file (``dataset.markerset``) says which files are which
    trials and which labels to keep: ``markers.parquet`` holds each trial's
    arm markers (the segments', then the extra markers) and trunk markers in
    that order, ``static.parquet`` each subject's static trial with the
    landmarks after them. Every recording is first turned from the lab's
    frame into the project's (the marker set's ``lab``), and each subject's
    still posture is checked against the declared up axis
    (:func:`~pipeline.stages.synth.importer.check_lab_axes`). Where the set
    has no ``files.static`` and a cluster model, ``static.parquet`` holds
    instead the stillest window of each subject's trials
    (``dataset.posture``; the manifest's ``still_windows`` says which). The
    manifest carries the marker set itself (``marker_set``), so calibrate
    and identify build the marker model from the dataset alone, and the
    lab-axis check (``lab``: the axes, each subject's trunk tilt). The
    dataset's task table (``task_table``: id, name and class of each selected
    task, :mod:`pipeline.core.artifacts.tasks`) is what the later stages
    group by. The import summary is ``trials`` (the imported
    ``[subject, task, rep]``) and ``missing_trials`` (the combinations of the
    selection's filters that no file records), also logged.
    """
    folder, mset = recorded_dir(cfg), markerset(cfg)
    selection = recorded_selection(cfg, folder, mset)
    posture = cfg.dataset.posture
    rotation = mset.lab.rotation
    if selection.missing:
        log.warning("synth: %d trial(s) of dataset.subjects x tasks x reps are not recorded under %s and are not "
                    "imported: %s", len(selection.missing), folder,
                    ", ".join(str(k) for k in selection.missing[:importer.LISTED])
                    + (f" and {len(selection.missing) - importer.LISTED} more"
                       if len(selection.missing) > importer.LISTED else ""))
    tasks = task_ids(cfg.dataset.tasks)
    names, static_names = mset.trial_markers, mset.static_markers
    window_names = importer.window_labels(mset)
    # What a window keeps: a static trial's markers where it stands in for one, else the trunk's for the check.
    kept_names = static_names if importer.posture_from_trials(mset) else mset.trunk_markers
    tilts: dict[int, float] = {}
    statics: dict[int, RecordedTrial] = {}
    for s, path in selection.statics.items():
        statics[s] = _project_frame(read_recording(path), rotation)
        tilts[s] = importer.check_lab_axes(
            s, path, _mean_posture(statics[s].select(mset.trunk_markers), mset.trunk_markers), mset, posture)
    windowed = [s for s in subject_ids(cfg.dataset.subjects) if s not in statics]
    windows: dict[int, importer.StillPosture | None] = dict.fromkeys(windowed)
    # A rigid plate's orientation is known in any frame: its mean over a trial checks the axes where no window is.
    trunk_means: dict[int, tuple[Path, dict[str, np.ndarray]]] = {}
    # Filled while the trials stream into markers.parquet.
    frames_per_trial: list[int] = []
    durations_s: list[float] = []
    rates_hz: set[float] = set()

    def trial_tables() -> Iterator[pa.Table]:
        for (s, t, r), path in selection.trials.items():
            trial = _project_frame(read_recording(path), rotation)
            frames_per_trial.append(trial.markers_mm.shape[0])
            durations_s.append((trial.markers_mm.shape[0] - 1) / trial.rate_hz)
            rates_hz.add(trial.rate_hz)
            if s in windows:
                windows[s] = importer.still_posture(windows[s], path, trial.rate_hz, trial.select(window_names),
                                                    trial.select(kept_names), kept_names, posture)
                if not importer.posture_from_trials(mset) and s not in trunk_means:
                    trunk_means[s] = (path, _mean_posture(trial.select(mset.trunk_markers), mset.trunk_markers))
            yield _recorded_table((s, t, r), trial, names)

    out.mkdir(parents=True, exist_ok=True)
    write_tables(trial_tables(), out / MARKERS_FILE, MARKERS)
    extra: dict[str, Any] = {}
    still: dict[int, importer.StillPosture] = {}
    for s in windowed:
        if windows[s] is None and s in trunk_means:
            log.info("synth: subject %d has no window with every trunk marker visible for %g s: its lab axes are "
                     "checked on the trunk markers' mean over %s", s, posture.window_s, trunk_means[s][0])
            tilts[s] = importer.check_lab_axes(s, trunk_means[s][0], trunk_means[s][1], mset, posture)
            continue
        still[s] = importer.check_still(s, windows[s], mset, posture)
        log.info("synth: subject %d's still posture: %s frames %d-%d (%.2f s), fastest marker %.1f mm/s", s,
                 still[s].path.relative_to(folder), still[s].window.first_frame,
                 still[s].window.first_frame + still[s].window.n_frames - 1,
                 still[s].window.n_frames / still[s].rate_hz, still[s].window.max_speed_mm_s)
        tilts[s] = importer.check_lab_axes(s, still[s].path, _mean_posture(still[s].markers_mm, kept_names), mset,
                                           posture)
    if still:
        extra["still_windows"] = {str(s): w.record(folder) for s, w in still.items()}
    if importer.posture_from_trials(mset):
        # The cluster model reads its static posture from static.parquet: the windows stand in for static trials.
        statics = {s: RecordedTrial(w.path, w.rate_hz, w.markers_mm, w.names) for s, w in still.items()}
    if statics:
        write_tables((_recorded_table((s, 0, 0), trial, static_names) for s, trial in statics.items()),
                     out / STATIC_FILE, MARKERS)
        extra["static_markers"] = list(static_names)
    if len(rates_hz) != 1:
        raise ConfigError(f"{folder}: trials have different frame rates {sorted(rates_hz)}")
    manifest = dataset_manifest(
        cfg, source="recorded", rate_hz=rates_hz.pop(), marker_model=str(mset.model.kind),
        arm_markers=list(mset.arm_markers), chest_markers=list(mset.trunk_markers), n_trials=len(selection.trials),
        n_frames=sum(frames_per_trial), durations_s=durations_s, marker_set=mset.to_dict(), **extra,
        task_labels={str(t): mset.task_label(t) for t in tasks},
        lab={"up": mset.lab.up, "forward": mset.lab.forward or default_forward(mset.lab.up),
             "rotation": rotation.tolist(), "trunk_tilt_deg": {str(s): tilts[s] for s in sorted(tilts)}},
        **{TASK_TABLE: mset.task_table.restricted(tasks).to_records()},
        trials=[list(k) for k in selection.trials], missing_trials=[list(k) for k in selection.missing],
    )
    write_file_manifests(out)
    write_json(manifest, out / MANIFEST)
    return manifest


#: An export's record in its folder (``<raw_dir>/<format>/``: ``c3d/``, ``trc/``).
EXPORT_RECORD = "export.json"
#: The writer of each export format (``synth.export``), ``(path, rate_hz, marker_names, markers_mm)``.
EXPORT_WRITERS = {"c3d": write_c3d, "trc": write_trc}


def export_name(subject: int, task: int, rep: int, fmt: str = "c3d") -> str:
    """``S<subject>/S<subject>_T<task>_R<rep>.<fmt>``, the naming ``conf/markerset/phase_space.yaml`` reads."""
    return f"S{subject:02d}/S{subject:02d}_T{task:02d}_R{rep}.{fmt}"


def export_recordings(raw_dir: Path, fmt: str) -> Path:
    """Write every trial of a raw dataset as one ``fmt`` file (``synth.export=c3d`` or ``trc``), atomically.

    The files go to ``<raw_dir>/<fmt>/`` as :func:`export_name` names them
    (returned: that folder), the lab-frame markers in mm. C3D: ``POINT:UNITS``
    ``mm``, ``POINT:RATE``, ``POINT:LABELS``, an occluded sample with
    residual -1. TRC: ``Units`` ``mm``, ``DataRate``, the labels on line 4, an
    occluded sample as empty cells. The coordinates are the dataset's own
    float32 values, which C3D stores exactly and TRC prints to 9 significant
    digits (enough to give every float32 back), so importing the folder with
    ``dataset.markerset=phase_space`` gives back the same ``markers.parquet``
    content. No static trial is written: the Phase Space marker model needs
    none (the supports' layouts are known and calibration starts from the
    nominal parameters of the marker-set file).
    """
    write = EXPORT_WRITERS[fmt]
    manifest = read_manifest(raw_dir)
    folder = raw_dir / fmt
    rate_hz = float(manifest["rate_hz"])
    n_trials = 0
    with atomic_path(folder) as tmp:
        tmp.mkdir(parents=True)
        for subject in manifest["subjects"]:
            for trial in read_subject_trials(raw_dir, subject):
                path = tmp / export_name(*trial.key, fmt)
                path.parent.mkdir(exist_ok=True)
                write(path, rate_hz, trial.marker_names, trial.markers_mm)
                n_trials += 1
        write_json({"format": f"pipeline-{fmt}-export/1", "dataset": manifest["name"], "markerset": "phase_space",
                    "n_trials": n_trials, "rate_hz": rate_hz, "naming": export_name(1, 9, 1, fmt)},
                   tmp / EXPORT_RECORD)
    return folder
