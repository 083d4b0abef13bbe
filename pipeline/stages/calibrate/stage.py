"""The calibrate stage: per-subject calibration of the 14 marker-model parameters (paper eq. 1-2).

Reads ``data/raw/<dataset>/`` (markers, manifest), writes to
``data/processed/<dataset>/``:

* ``calibration.parquet``: one row per calibrated subject: ``subject``, the
  14 parameters (:data:`pipeline.core.markers.PARAM_NAMES`, units in the
  names), ``residual_rms_mm`` (RMS marker distance of the fit),
  ``n_frames_used`` (N_p actually used), ``n_residuals`` (marker samples),
  ``n_outliers`` (samples beyond ``calibrate.outlier_mm``, left out of the RMS),
  ``nfev``, ``at_bounds`` (parameters that ended on a D_p bound) and
  ``status`` (the optimiser's message);
* ``calibrate_rejected.parquet``: subjects that could not be calibrated and why;

and ``calibrate.rrd`` in the run folder (measured vs predicted markers and the
calibrated skeleton at each subject's calibration frames). The math is in
:mod:`pipeline.stages.calibrate.calibration` and :mod:`pipeline.core.chest_frame`.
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

from pipeline.stages.calibrate.calibration import calibrate_subject
from pipeline.config import Config
from pipeline.config.chest import ChestFrameConfig
from pipeline.core import rrlog
from pipeline.core.types import FloatArray
from pipeline.core.context import RunContext, selection_from_config
from pipeline.core.errors import ConfigError, PipelineError, StageFailed
from pipeline.core.io import write_table
from pipeline.core.markers import PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.rawdata import MANIFEST, MARKERS_FILE, read_manifest
from pipeline.core.rejections import Rejections
from pipeline.core.trials import TrialKey
from pipeline.core.subject_markers import check_marker_names, load_subject, marker_model_for
from pipeline.core.parallel import map_subjects

log = logging.getLogger(__name__)

CALIBRATION_FILE = "calibration.parquet"
REJECTED_FILE = "calibrate_rejected.parquet"

#: Schema of ``calibration.parquet``.
CALIBRATION = pa.schema(
    [pa.field("subject", pa.int16(), nullable=False)]
    + [pa.field(p, pa.float64(), nullable=False) for p in PARAM_NAMES]
    + [
        pa.field("residual_rms_mm", pa.float64(), nullable=False),
        pa.field("n_frames_used", pa.int32(), nullable=False),
        pa.field("n_residuals", pa.int32(), nullable=False),
        pa.field("n_outliers", pa.int32(), nullable=False),
        pa.field("nfev", pa.int32(), nullable=False),
        pa.field("at_bounds", pa.string(), nullable=False),
        pa.field("status", pa.string(), nullable=False),
    ]
)


def initial_params(cfg: Any) -> FloatArray | None:
    """p_0 from ``calibrate.initial_params``; None: each subject's model's nominal values."""
    if cfg.calibrate.initial_params is None:
        return None
    p0 = np.asarray(cfg.calibrate.initial_params, dtype=float)
    if p0.shape != (len(PARAM_NAMES),):
        raise ConfigError(f"calibrate.initial_params must list {len(PARAM_NAMES)} values {PARAM_NAMES}, got {p0.size}")
    return p0


def validate(cfg: Config) -> None:
    """Nothing beyond the typed config's own checks (:class:`pipeline.config.calibrate.CalibrateConfig`)."""


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The raw dataset (synth stage)."""
    return [ctx.raw_dir / MANIFEST, ctx.raw_dir / MARKERS_FILE]


@dataclass(frozen=True)
class SubjectJob:
    """Everything a worker needs to calibrate one subject (plain, picklable values)."""

    raw_dir: Path
    subject: int
    tasks: tuple[int, ...]
    hand_length_mm: float
    manifest: dict
    p0: FloatArray | None  # None: the subject's marker model's nominal values
    deviation: FloatArray
    lower_q: FloatArray
    upper_q: FloatArray
    n_frames: int
    loss: str
    f_scale_mm: float
    max_nfev: int
    max_residual_mm: float
    outlier_mm: float
    n_restarts: int
    seed: int
    chest: ChestFrameConfig


@dataclass(frozen=True)
class SubjectOutcome:
    """A worker's answer: the calibration row, or why there is none, and what to log."""

    subject: int
    n_trials: int
    row: dict | None
    reason: str | None
    frames_mm: FloatArray | None = None  # (N_p, 16, 3) measured markers at the calibration frames
    q_rad: FloatArray | None = None  # (N_p, 7) their fitted poses
    params: FloatArray | None = None
    model: RigidSupportMarkerModel | None = None  # the subject's marker model (cluster sets differ per subject)


def calibrate_one(job: SubjectJob) -> SubjectOutcome:
    """Load, fit and summarise one subject (runs in a worker)."""
    try:
        model = marker_model_for(job.manifest, job.raw_dir, job.subject, job.hand_length_mm)
        data = load_subject(job.raw_dir, job.subject, job.tasks, model, job.chest)
    except PipelineError as exc:
        return SubjectOutcome(job.subject, 0, None, f"cannot read the subject's markers: {exc}")
    p0 = model.nominal_params.copy() if job.p0 is None else job.p0
    try:
        # One BLAS thread: the workers already use every core.
        with threadpool_limits(1):
            result = calibrate_subject(
                data.markers_mm, model, p0, job.deviation, job.lower_q, job.upper_q,
                n_frames=job.n_frames, loss=job.loss, f_scale_mm=job.f_scale_mm, max_nfev=job.max_nfev,
                max_residual_mm=job.max_residual_mm, outlier_mm=job.outlier_mm, n_restarts=job.n_restarts, seed=job.seed * 1000 + job.subject,
            )
    except (ValueError, np.linalg.LinAlgError) as exc:
        return SubjectOutcome(job.subject, data.n_trials, None, f"calibration failed: {exc}")
    if not result.converged:
        return SubjectOutcome(
            job.subject, data.n_trials, None,
            f"calibration did not converge: residual RMS {result.residual_rms_mm:.2f} mm "
            f"(limit calibrate.max_residual_mm={job.max_residual_mm}); {result.status}",
        )
    row = {"subject": job.subject, **dict(zip(PARAM_NAMES, result.params.tolist())),
           "residual_rms_mm": result.residual_rms_mm, "n_frames_used": len(result.frames),
           "n_residuals": result.n_residuals, "n_outliers": result.n_outliers, "nfev": result.nfev, "at_bounds": ",".join(result.at_bounds),
           "status": result.status}
    return SubjectOutcome(job.subject, data.n_trials, row, None, frames_mm=data.markers_mm[result.frames],
                          q_rad=result.q_rad, params=result.params, model=model)


def _log_recording(path: Path, outcomes: list[SubjectOutcome]) -> None:
    """Measured vs predicted markers and the skeleton at each logged subject's calibration frames.

    The calibration frames are laid one per second on the ``time`` timeline,
    under ``calibration/sNN``; the residual of each frame is a time series.
    """
    with rrlog.recording(path, "pipeline/calibrate", blueprint=rrlog.trial_blueprint()) as rec:
        offset = 0.0
        for out in outcomes:
            predicted, pose = out.model.predict_with_pose(out.q_rad, out.params)
            residual = np.sqrt(np.nanmean(np.sum((out.frames_mm - predicted) ** 2, axis=-1), axis=1))
            t = np.arange(len(out.q_rad), dtype=float)
            offset = rrlog.log_trial(
                rec, f"calibration/s{out.subject:02d}", offset, t,
                markers_mm={"arm": out.frames_mm, "predicted": predicted},
                skeleton_mm={"skeleton": pose.points_mm},
                series={"residual_mm": (residual[:, None], ["rms"]), "joints": (out.q_rad, [f"q{i}" for i in range(1, 8)])},
            )


def run(cfg: Any, ctx: RunContext) -> None:
    """Calibrate every selected subject; write the table, the rejections and the recording."""
    start = time.perf_counter()
    manifest = read_manifest(ctx.raw_dir)
    check_marker_names(manifest, ctx.raw_dir / MANIFEST)
    selection = selection_from_config(cfg.dataset, manifest["subjects"], manifest["tasks"])
    lower, upper = cfg.arm.limits_rad()
    c = cfg.calibrate
    jobs = [
        (SubjectJob(
            raw_dir=ctx.raw_dir, subject=s, tasks=tuple(selection.tasks), hand_length_mm=float(cfg.arm.hand_length_mm),
            manifest=manifest, p0=initial_params(cfg), deviation=np.asarray(c.deviations(), dtype=float), lower_q=lower, upper_q=upper,
            n_frames=int(c.n_frames), loss=str(c.loss), f_scale_mm=float(c.f_scale_mm), max_nfev=int(c.max_nfev),
            max_residual_mm=float(c.max_residual_mm), outlier_mm=float(c.outlier_mm), n_restarts=int(c.n_restarts), seed=int(cfg.seed),
            chest=cfg.chest,
        ),)
        for s in selection.subjects
    ]
    rejected = Rejections("calibrate")
    rows: list[dict] = []
    outcomes: list[SubjectOutcome] = []
    for out in map_subjects(calibrate_one, jobs, cfg.compute, desc="calibrate", count=lambda o: o.n_trials):
        if out.row is None:
            rejected.add(out.subject, out.reason or "unknown", logger=log)
        else:
            rows.append(out.row)
            outcomes.append(out)
    rejected.write(ctx.processed_dir)
    if not rows:
        raise StageFailed(
            f"calibrate: no subject of {ctx.raw_dir} could be calibrated; see {ctx.processed_dir / REJECTED_FILE}"
        )
    table = pa.Table.from_pylist(rows, schema=CALIBRATION)
    write_table(table, ctx.processed_dir / CALIBRATION_FILE)
    rms = table["residual_rms_mm"].to_numpy()
    log.info(
        "calibrate: %d subject(s) calibrated, %d rejected; residual RMS median %.2f mm, max %.2f mm; %s (%.1f s)",
        len(rows), len(rejected), float(np.median(rms)), float(rms.max()), ctx.processed_dir / CALIBRATION_FILE,
        time.perf_counter() - start,
    )
    if cfg.rerun.enabled:
        # Same sample as the other stages: the subjects of the sampled trials.
        keys = [(s, t, r) for s in selection.subjects for t in selection.tasks for r in range(1, int(manifest["reps"]) + 1)]
        chosen = {s for s, _, _ in rrlog.select_trials(keys, cfg.rerun.trials, cfg.rerun.sample_size)}
        path = ctx.run_dir / "calibrate.rrd"
        _log_recording(path, [o for o in outcomes if o.subject in chosen])
        log.info("calibrate: Rerun recording %s", path)
