"""The identify stage: EKF joint-angle identification of every trial (paper eq. 3).

Reads the raw markers and ``calibration.parquet``; writes to
``data/processed/<dataset>/``:

* ``joints/subject-NN.parquet``: one file per subject, all with the schema
  :data:`JOINTS` (``subject, task, rep, frame, time_s, q1..q7`` in rad, plus
  ``n_markers`` used in the frame's update, ``quality_flags`` (bit 1: no usable
  marker, the angles are predicted/smoothed only; bit 2: a support had no
  usable marker; bit 4: clamped to a joint limit; bit 8: poorly determined,
  some joint's filtered std above ``identify.uncertain_std_rad``, e.g. near
  the q2 = +-90 deg singularity) and ``ok`` (False where bit 1 is set)), so ``pyarrow.parquet.read_table(joints_dir)`` reads them
  all. Angles are never NaN;
* ``identify_trials.parquet``: per trial, innovation and residual RMS (mm),
  missing / gated marker samples, frames without markers, whether accepted;
* ``identify_rejected.parquet``: trials and subjects left out, and why;

and ``identify.rrd`` in the run folder (measured vs predicted markers,
skeleton and joint angles of the sampled trials). The filter is in
:mod:`pipeline.stages.identify.ekf`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from threadpoolctl import threadpool_limits

from pipeline.stages.calibrate import stage as calibrate_stage
from pipeline.core.chest_frame import ChestFrameSettings
from pipeline.core import rrlog
from pipeline.core.types import FloatArray
from pipeline.core.context import RunContext, selection_from_config
from pipeline.core.errors import ConfigError, DataError, PipelineError, StageFailed
from pipeline.core.io import atomic_path, read_table, write_table
from pipeline.core.marker_chain import MarkerChain, support_counts
from pipeline.core.markers import PARAM_NAMES
from pipeline.core.rawdata import MANIFEST, MARKERS_FILE, read_manifest
from pipeline.core.schemas import JOINT_COLUMNS, TRIAL_FIELDS
from pipeline.stages.identify.ekf import FLAG_CLAMPED, FLAG_NO_MARKER, FLAG_SUPPORT_MISSING, FLAG_UNCERTAIN, EkfSettings, initial_states, residual_ss, run_ekf
from pipeline.core.rejections import Rejected
from pipeline.core.subject_markers import check_marker_names, load_subject, marker_model_for
from pipeline.core.parallel import map_subjects

log = logging.getLogger(__name__)

JOINTS_DIR = "joints"
TRIALS_FILE = "identify_trials.parquet"
REJECTED_FILE = "identify_rejected.parquet"

#: Schema of every file in ``joints/``.
JOINTS = pa.schema(
    TRIAL_FIELDS
    + [pa.field("frame", pa.int32(), nullable=False), pa.field("time_s", pa.float64(), nullable=False)]
    + [pa.field(q, pa.float64(), nullable=False) for q in JOINT_COLUMNS]
    + [
        pa.field("n_markers", pa.int8(), nullable=False),
        pa.field("quality_flags", pa.uint8(), nullable=False),
        pa.field("ok", pa.bool_(), nullable=False),
    ]
)
#: Schema of ``identify_trials.parquet``.
TRIALS = pa.schema(
    TRIAL_FIELDS
    + [
        pa.field("n_frames", pa.int32(), nullable=False),
        pa.field("innovation_rms_mm", pa.float64()),  # |y - f(q_k|k-1)| over the used samples
        pa.field("residual_rms_mm", pa.float64()),  # |y - f(q_k)| of the final angles over the used samples
        pa.field("init_rms_mm", pa.float64()),  # residual of the initial least-squares fit
        pa.field("n_missing", pa.int32(), nullable=False),  # marker samples missing (occluded or no chest fit)
        pa.field("n_gated", pa.int32(), nullable=False),  # marker samples rejected by the innovation gate
        pa.field("n_no_marker_frames", pa.int32(), nullable=False),
        pa.field("n_support_missing_frames", pa.int32(), nullable=False),
        pa.field("n_clamped_frames", pa.int32(), nullable=False),
        pa.field("n_uncertain_frames", pa.int32(), nullable=False),
        pa.field("n_chest_missing_frames", pa.int32(), nullable=False),
        pa.field("n_chest_interpolated_frames", pa.int32(), nullable=False),  # chest pose bridged across a gap
        pa.field("accepted", pa.bool_(), nullable=False),
    ]
)


def ekf_settings(cfg: Any) -> EkfSettings:
    """The filter's settings from ``identify.*`` and ``arm.joint_limits_rad``."""
    c = cfg.identify
    lower, upper = calibrate_stage.joint_limits(cfg)
    q_std = np.asarray(c.process_std_rad, dtype=float)
    return EkfSettings(
        process_std_rad=q_std, measurement_std_mm=float(c.measurement_std_mm), initial_std_rad=float(c.initial_std_rad),
        gate_mm=float(c.gate_mm), max_iterations=int(c.max_iterations), relin_tol_rad=float(c.relin_tol_rad),
        smoother=bool(c.smoother), lower_rad=lower, upper_rad=upper, uncertain_std_rad=float(c.uncertain_std_rad),
    )


def validate(cfg: Any) -> None:
    """Check this stage's options (ConfigError naming the key)."""
    c = cfg.identify
    calibrate_stage.joint_limits(cfg)
    calibrate_stage.validate_chest(cfg)
    q_std = np.asarray(c.process_std_rad, dtype=float)
    if q_std.shape != (7,) or not np.all(q_std > 0):
        raise ConfigError(f"identify.process_std_rad must be 7 positive values (q1..q7), got {list(c.process_std_rad)}")
    for name in ("measurement_std_mm", "initial_std_rad", "gate_mm", "relin_tol_rad", "max_residual_mm", "uncertain_std_rad"):
        if not float(getattr(c, name)) > 0:
            raise ConfigError(f"identify.{name} must be > 0, got {getattr(c, name)}")
    if int(c.max_iterations) < 1:
        raise ConfigError(f"identify.max_iterations must be >= 1, got {c.max_iterations}")
    if int(c.initial_frames) < 1:
        raise ConfigError(f"identify.initial_frames must be >= 1, got {c.initial_frames}")
    for name in ("max_unobserved_fraction", "max_gated_fraction"):
        if not 0.0 <= float(getattr(c, name)) <= 1.0:
            raise ConfigError(f"identify.{name} must be in [0, 1], got {getattr(c, name)}")


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The raw dataset and the calibrate stage's table."""
    return [ctx.raw_dir / MANIFEST, ctx.raw_dir / MARKERS_FILE, ctx.processed_dir / calibrate_stage.CALIBRATION_FILE]


@dataclass(frozen=True)
class IdentifyJob:
    """Everything a worker needs for one subject (plain, picklable values)."""

    raw_dir: Path
    subject: int
    tasks: tuple[int, ...]
    hand_length_mm: float
    manifest: dict
    params: FloatArray
    settings: EkfSettings
    initial_frames: int
    max_unobserved_fraction: float
    max_residual_mm: float
    max_gated_fraction: float
    chest: ChestFrameSettings
    log_keys: frozenset


@dataclass(frozen=True)
class LoggedTrial:
    """What the recording shows of one trial."""

    key: tuple[int, int, int]
    time_s: FloatArray
    markers_mm: FloatArray
    q_rad: FloatArray
    innovation_mm: FloatArray
    predicted_mm: FloatArray  # markers the fitted model predicts
    skeleton_mm: FloatArray  # shoulder, elbow, wrist, hand centre


@dataclass(frozen=True)
class IdentifyOutcome:
    subject: int
    n_trials: int
    joints: pa.Table | None
    trial_rows: list[dict]
    rejected: list[tuple[int, int, str]]  # (task, rep, reason)
    subject_reason: str | None
    logged: list[LoggedTrial]
    n_frames: int = 0


def _per_trial_sum(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Sum of ``values`` (n_frames, ...) over each trial's frames."""
    return np.add.reduceat(values, offsets[:-1], axis=0) if len(values) else np.zeros(len(offsets) - 1)


def identify_subject(job: IdentifyJob) -> IdentifyOutcome:
    """Identify every selected trial of one subject (runs in a worker)."""
    try:
        model = marker_model_for(job.manifest, job.raw_dir, job.subject, job.hand_length_mm)
        data = load_subject(job.raw_dir, job.subject, job.tasks, model, job.chest)
    except PipelineError as exc:
        return IdentifyOutcome(job.subject, 0, None, [], [], f"cannot read the subject's markers: {exc}", [])
    chain = MarkerChain.from_model(model, job.params)
    y, off = data.markers_mm, data.offsets
    with threadpool_limits(1):
        x0, init_rms = initial_states(y, off, chain, job.settings, job.initial_frames)
        res = run_ekf(y, off, chain, job.settings, x0)
        resid = residual_ss(res.q_rad, y, res.used, chain)
    n_frames = np.diff(off)
    visible_count = support_counts(y, chain).sum(axis=1)
    used_count = _per_trial_sum(res.n_used.astype(np.int64), off)
    with np.errstate(invalid="ignore", divide="ignore"):
        innovation_rms = np.sqrt(_per_trial_sum(res.innovation_ss_mm2, off) / used_count)
        residual_rms = np.sqrt(_per_trial_sum(resid, off) / used_count)
    no_marker = _per_trial_sum((res.flags & FLAG_NO_MARKER).astype(bool).astype(np.int64), off)
    support_missing = _per_trial_sum((res.flags & FLAG_SUPPORT_MISSING).astype(bool).astype(np.int64), off)
    clamped = _per_trial_sum((res.flags & FLAG_CLAMPED).astype(bool).astype(np.int64), off)
    uncertain = _per_trial_sum((res.flags & FLAG_UNCERTAIN).astype(bool).astype(np.int64), off)
    missing = _per_trial_sum(model.n_markers - visible_count, off)
    gated = _per_trial_sum(res.n_gated.astype(np.int64), off)
    chest_missing = _per_trial_sum((~data.chest_ok).astype(np.int64), off)
    chest_bridged = _per_trial_sum(data.chest_interpolated.astype(np.int64), off)
    accepted = np.ones(data.n_trials, dtype=bool)
    rejected: list[tuple[int, int, str]] = []
    rows: list[dict] = []
    for i, (s, t, r) in enumerate(data.keys):
        reason = None
        if used_count[i] == 0:
            reason = "no usable marker in any frame"
        elif no_marker[i] > job.max_unobserved_fraction * n_frames[i]:
            reason = (f"{no_marker[i]} of {n_frames[i]} frames have no usable marker "
                      f"(limit identify.max_unobserved_fraction={job.max_unobserved_fraction})")
        elif gated[i] > job.max_gated_fraction * (n_frames[i] * model.n_markers - missing[i]):
            reason = (f"the innovation gate rejected {gated[i]} of {n_frames[i] * model.n_markers - missing[i]} visible "
                      f"marker samples (limit identify.max_gated_fraction={job.max_gated_fraction}): "
                      "marker swaps or a lost track")
        elif not residual_rms[i] <= job.max_residual_mm:
            reason = (f"marker residual RMS {residual_rms[i]:.1f} mm after identification "
                      f"(limit identify.max_residual_mm={job.max_residual_mm}): the filter diverged or the data is bad")
        if reason is not None:
            accepted[i] = False
            rejected.append((t, r, reason))
        rows.append({
            "subject": s, "task": t, "rep": r, "n_frames": int(n_frames[i]),
            "innovation_rms_mm": float(innovation_rms[i]) if used_count[i] else None,
            "residual_rms_mm": float(residual_rms[i]) if used_count[i] else None,
            "init_rms_mm": float(init_rms[i]) if np.isfinite(init_rms[i]) else None,
            "n_missing": int(missing[i]), "n_gated": int(gated[i]), "n_no_marker_frames": int(no_marker[i]),
            "n_support_missing_frames": int(support_missing[i]), "n_clamped_frames": int(clamped[i]), "n_uncertain_frames": int(uncertain[i]),
            "n_chest_missing_frames": int(chest_missing[i]),
            "n_chest_interpolated_frames": int(chest_bridged[i]), "accepted": bool(accepted[i]),
        })
    keep = np.repeat(accepted, n_frames)
    joints = None
    if keep.any():
        keys = np.repeat(np.asarray(data.keys, dtype=np.int64), n_frames, axis=0)[keep]
        frame = np.concatenate([np.arange(n, dtype=np.int32) for n in n_frames])[keep]
        q = res.q_rad[keep]
        columns = {
            "subject": keys[:, 0].astype(np.int16), "task": keys[:, 1].astype(np.int8), "rep": keys[:, 2].astype(np.int8),
            "frame": frame, "time_s": np.concatenate(data.time_s)[keep],
            **{name: q[:, j] for j, name in enumerate(JOINT_COLUMNS)},
            "n_markers": res.n_used[keep].astype(np.int8), "quality_flags": res.flags[keep],
            "ok": (res.flags[keep] & FLAG_NO_MARKER) == 0,
        }
        joints = pa.table(columns, schema=JOINTS)
    logged = []
    for i, key in enumerate(data.keys):
        if key in job.log_keys and accepted[i]:
            sl = data.trial(i)
            with np.errstate(invalid="ignore", divide="ignore"):
                innov = np.sqrt(res.innovation_ss_mm2[sl] / res.n_used[sl])
            predicted, pose = model.predict_with_pose(res.q_rad[sl], job.params)
            logged.append(LoggedTrial(key, data.time_s[i], y[sl], res.q_rad[sl], innov, predicted, pose.points_mm))
    return IdentifyOutcome(job.subject, data.n_trials, joints, rows, rejected, None, logged, n_frames=int(keep.sum()))


def read_calibration(path: Path) -> dict[int, FloatArray]:
    """Calibrated parameters per subject from ``calibration.parquet``."""
    table = read_table(path, producer="calibrate", required=["subject", *PARAM_NAMES])
    params = np.stack([table[p].to_numpy() for p in PARAM_NAMES], axis=1)
    if not np.all(np.isfinite(params)):
        raise DataError(f"{path}: non-finite calibrated parameters")
    return {int(s): params[i] for i, s in enumerate(table["subject"].to_numpy())}


def _log_recording(path: Path, trials: list[LoggedTrial]) -> None:
    with rrlog.recording(path, "pipeline/identify", blueprint=rrlog.trial_blueprint()) as rec:
        offset = 0.0
        for trial in sorted(trials, key=lambda t: t.key):
            offset = rrlog.log_trial(
                rec, rrlog.trial_entity(*trial.key), offset, trial.time_s,
                markers_mm={"arm": trial.markers_mm, "predicted": trial.predicted_mm},
                skeleton_mm={"skeleton": trial.skeleton_mm},
                series={"joints": (trial.q_rad, JOINT_COLUMNS), "innovation_mm": (trial.innovation_mm[:, None], ["rms"])},
            )


def run(cfg: Any, ctx: RunContext) -> None:
    """Identify every selected trial; write joints/, the trial table, the rejections and the recording."""
    start = time.perf_counter()
    manifest = read_manifest(ctx.raw_dir)
    check_marker_names(manifest, ctx.raw_dir / MANIFEST)
    selection = selection_from_config(cfg.dataset, manifest["subjects"], manifest["tasks"])
    calibration = read_calibration(ctx.processed_dir / calibrate_stage.CALIBRATION_FILE)
    settings = ekf_settings(cfg)
    c = cfg.identify
    all_keys = [(s, t, r) for s in selection.subjects for t in selection.tasks for r in range(1, int(manifest["reps"]) + 1)]
    log_keys = frozenset(rrlog.select_trials(all_keys, cfg.rerun.trials, cfg.rerun.sample_size)) if cfg.rerun.enabled else frozenset()
    rejected = Rejected("identify")
    jobs = []
    for s in selection.subjects:
        if s not in calibration:
            rejected.add(s, f"subject {s} has no calibration (see {calibrate_stage.REJECTED_FILE})", logger=log)
            continue
        jobs.append((IdentifyJob(
            raw_dir=ctx.raw_dir, subject=s, tasks=tuple(selection.tasks), hand_length_mm=float(cfg.arm.hand_length_mm),
            manifest=manifest, params=calibration[s], settings=settings, initial_frames=int(c.initial_frames),
            max_unobserved_fraction=float(c.max_unobserved_fraction), max_residual_mm=float(c.max_residual_mm),
            max_gated_fraction=float(c.max_gated_fraction),
            chest=ChestFrameSettings.from_config(cfg.calibrate.chest),
            log_keys=frozenset(k for k in log_keys if k[0] == s),
        ),))
    trial_rows: list[dict] = []
    logged: list[LoggedTrial] = []
    n_frames = 0
    n_subjects_written = 0
    with atomic_path(ctx.processed_dir / JOINTS_DIR) as tmp:
        tmp.mkdir(parents=True)
        for out in map_subjects(identify_subject, jobs, cfg.compute, desc="identify", count=lambda o: o.n_trials):
            if out.subject_reason is not None:
                rejected.add(out.subject, out.subject_reason, logger=log)
                continue
            for task, rep, reason in out.rejected:
                rejected.add(out.subject, reason, task, rep, logger=log)
            trial_rows.extend(out.trial_rows)
            logged.extend(out.logged)
            if out.joints is not None:
                write_table(out.joints, tmp / f"subject-{out.subject:02d}.parquet")
                n_frames += out.n_frames
                n_subjects_written += 1
        rejected.write(ctx.processed_dir / REJECTED_FILE)
        write_table(pa.Table.from_pylist(trial_rows, schema=TRIALS), ctx.processed_dir / TRIALS_FILE)
        if n_subjects_written == 0:
            # Leave any earlier joints/ in place: nothing new to replace it with.
            raise StageFailed(
                f"identify: no trial of {ctx.raw_dir} could be identified; see {ctx.processed_dir / REJECTED_FILE}"
            )
    n_ok = sum(r["accepted"] for r in trial_rows)
    innov = np.array([r["innovation_rms_mm"] for r in trial_rows if r["accepted"]], dtype=float)
    log.info(
        "identify: %d trial(s), %d frames identified, %d rejected; innovation RMS median %.2f mm, max %.2f mm; %s (%.1f s)",
        n_ok, n_frames, len(rejected), float(np.median(innov)), float(np.max(innov)),
        ctx.processed_dir / JOINTS_DIR, time.perf_counter() - start,
    )
    if cfg.rerun.enabled:
        path = ctx.run_dir / "identify.rrd"
        _log_recording(path, logged)
        log.info("identify: Rerun recording %s", path)
