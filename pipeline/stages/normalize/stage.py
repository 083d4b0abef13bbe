"""The normalize stage: every trial onto a common normalised-time grid (eq. 4).

Reads ``<processed>/joints/`` (identify stage), writes

* ``<processed>/normalized.parquet`` (:mod:`pipeline.core.artifacts.normalized`):
  ``subject, task, rep, sample, t_norm, q1..q7`` (rad) and per trial
  ``stretch`` (S_i), ``shift_s`` (T_i, s), ``reference_duration_s`` and
  ``rms_rad`` (eq. 4's RMS residual; NaN for dtw/elastic);
* ``<processed>/normalize_rejected.parquet`` (:mod:`pipeline.core.rejections`):
  every trial left out, ``reason`` a short code (``too_short``, ``flat``,
  ``nan_samples``, ``bad_time``, ``flat_reference``, ``warp_out_of_range``,
  ``shape_mismatch``, ``non_finite``) and ``detail`` a sentence;
* ``<run>/normalize_summary.json`` and ``<run>/normalize.rrd``.

Every trial of the dataset is normalised (the analysis selection,
``dataset.task_class`` / ``exclude_subjects``, is applied by the fpca stage),
so one ``normalized.parquet`` serves every sweep job. The math is in
:mod:`pipeline.stages.normalize.joint_trials` (splitting and checking trials)
and :mod:`pipeline.stages.normalize.time_warping` (eq. 4 and the alternatives).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import Config
from pipeline.core.artifacts.joints import joints_folder, read_joints
from pipeline.core.artifacts.normalized import NormalizedCurves, write_normalized
from pipeline.core.context import RunContext
from pipeline.core.errors import DataError, StageFailed
from pipeline.core.io import write_json
from pipeline.core.rejections import Rejections
from pipeline.stages.normalize.joint_trials import JointTrial, clean_trial, split_trials
from pipeline.stages.normalize.time_warping import normalize_trials

log = logging.getLogger(__name__)


def settings(cfg: Config) -> dict[str, Any]:
    """What the normalisation depends on (its output key): normalize.*."""
    return {"normalize": asdict(cfg.normalize)}


def validate(cfg: Config) -> None:
    """Nothing beyond the typed config's own checks (:class:`pipeline.config.normalize.NormalizeConfig`)."""


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The identify stage's joint-angle tables."""
    return [joints_folder(ctx.stage_dir("identify"))]


def run(cfg: Config, ctx: RunContext) -> None:
    """Read the joint tables, normalise every trial, write the outputs."""
    c = cfg.normalize
    folder = joints_folder(ctx.stage_dir("identify"))
    start = time.perf_counter()
    raw = split_trials(read_joints(ctx.stage_dir("identify")))
    if not raw:
        raise DataError(f"{folder}: no trials")
    rejections = Rejections("normalize")
    trials: list[JointTrial] = []
    for key, time_s, q in raw:
        tr = clean_trial(key, time_s, q, min_frames=c.min_frames, max_gap_frames=c.max_gap_frames, flat_tol_rad=c.flat_tol_rad)
        if isinstance(tr, JointTrial):
            trials.append(tr)
        else:
            rejections.add(tr.key, tr.reason, tr.detail)
    t_read = time.perf_counter() - start
    result = normalize_trials(trials, c)
    t_warp = time.perf_counter() - start - t_read
    for r in result.rejected:
        rejections.add(r.key, r.reason, r.detail)
    rejected_path = rejections.write(ctx.out_dir)
    if rejections:
        log.warning("normalize: %d of %d trials rejected %s (see %s)", len(rejections), len(raw), rejections.counts(), rejected_path.name)
    if not result.keys:
        raise StageFailed(f"normalize: every trial of {folder} was rejected; see {rejected_path.name} in the run folder")
    write_normalized(
        NormalizedCurves(keys=result.keys, t_norm=result.t_norm, curves=result.curves, stretch=result.stretch,
                         shift_s=result.shift_s, reference_duration_s=result.reference_duration_s, rms_rad=result.rms_rad),
        ctx.out_dir,
    )
    summary = {
        "method": c.method,
        "reference": c.reference,
        "n_trials_in": len(raw),
        "n_trials_out": len(result.keys),
        "rejected": rejections.counts(),
        "movement_warp": [list(k) for k in result.movement_warp_keys],
        "references": {g: list(k) for g, k in result.references.items()},
        "stretch": {"min": float(result.stretch.min()), "median": float(np.median(result.stretch)), "max": float(result.stretch.max())},
        "shift_s": {"min": float(result.shift_s.min()), "median": float(np.median(result.shift_s)), "max": float(result.shift_s.max())},
        "rms_rad_median": float(np.nanmedian(result.rms_rad)) if np.isfinite(result.rms_rad).any() else None,
    }
    write_json(summary, ctx.run_dir / "normalize_summary.json")
    log.info(
        "normalize: %d trials (%s, reference %s) in %.2f s; stretch %.2f-%.2f",
        len(result.keys), c.method, c.reference, t_warp, result.stretch.min(), result.stretch.max(),
    )
    if result.movement_warp_keys:
        log.info("normalize: %d trial(s) whose eq. 4 fit was unusable (no interior minimum, or its window off the trial) "
                 "took the movement span warp: %s",
                 len(result.movement_warp_keys), ", ".join(str(k) for k in result.movement_warp_keys))
    if cfg.rerun.enabled:
        from pipeline.stages.normalize.recording import log_normalize_recording

        log_normalize_recording(ctx.run_dir / "normalize.rrd", trials, result, cfg.rerun.trials, cfg.rerun.sample_size)
