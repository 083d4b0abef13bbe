"""The normalize stage: every trial onto a common normalised-time grid (eq. 4).

Reads ``<processed>/joints/`` (identify stage), writes

* ``<processed>/normalized.parquet`` (:mod:`pipeline.core.artifacts.normalized`):
  ``subject, task, rep, sample, t_norm, q1..q7`` (rad) and per trial
  ``stretch`` (S_i), ``shift_s`` (T_i, s), ``reference_duration_s`` and
  ``rms_rad`` (eq. 4's RMS residual; NaN for dtw/elastic);
* ``<processed>/normalize_rejected.parquet`` (:mod:`pipeline.core.artifacts.rejections`):
  every trial left out, ``reason`` a short code (``too_short``, ``flat``,
  ``nan_samples``, ``bad_time``, ``flat_reference``, ``warp_out_of_range``,
  ``shape_mismatch``, ``non_finite``) and ``detail`` a sentence;
* ``<run>/normalize_summary.json`` and ``<run>/normalize.rrd``.

Every trial of the dataset is normalised (the analysis selection,
``dataset.task_class`` / ``exclude_subjects``, is applied by the fpca stage),
so one ``normalized.parquet`` serves every sweep job.

The joint angles are streamed, a few subjects at a time, never held whole:
a first pass reads and checks every trial once, keeps the checked trials on
disk (:mod:`pipeline.stages.normalize.writer`) and only their durations in
memory, which is all the choice of the references needs; a second pass reads
the checked trials back, aligns them batch by batch and writes each batch as
it is done (one more pass per ``normalize.reference_iterations``). Each
trial's warp depends only on the trial and its reference, so the output has
the same bits as aligning every trial at once. The math is in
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
from pipeline.config.normalize import NormalizeConfig
from pipeline.core.artifacts.joints import joints_folder, joints_partitions, read_joints_partition
from pipeline.core.artifacts.normalized import NormalizedCurves, normalized_writer, read_normalized
from pipeline.core.artifacts.rejections import Rejections
from pipeline.core.io.files import write_json
from pipeline.core.runs.context import RunContext
from pipeline.core.runs.rrlog import select_trials
from pipeline.core.vocabulary.errors import DataError, StageFailed
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages import spec_of
from pipeline.stages.normalize.joint_trials import JointTrial, Rejected, clean_trial, split_trials
from pipeline.stages.normalize.time_warping import ReferenceMeans, align_trials, choose_references
from pipeline.stages.normalize.writer import CleanedTrials

log = logging.getLogger(__name__)

#: Folder of the checked trials between the passes, inside the temporary output (removed before it is complete).
CLEANED_DIR = ".cleaned"
#: Trials aligned in one batched fit: enough to amortise numpy's per-call cost, few enough to stay in cache.
BATCH_TRIALS = 512


def settings(cfg: Config) -> dict[str, Any]:
    """What the normalisation depends on (its output key): normalize.*."""
    return {"normalize": asdict(cfg.normalize)}


def validate(cfg: Config) -> None:
    """Nothing beyond the typed config's own checks (:class:`pipeline.config.normalize.NormalizeConfig`)."""


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs normalize reads: its spec's ``reads`` (the identified joints)."""
    return spec_of(__name__).reads


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The identify stage's joint-angle tables."""
    return [joints_folder(ctx.stage_dir("identify"))]


def _clean_partition(path: Path, c: NormalizeConfig) -> tuple[list[JointTrial], list[Rejected]]:
    """One subject's trials, checked (:func:`clean_trial`): the usable ones and the rejected ones."""
    trials: list[JointTrial] = []
    rejected: list[Rejected] = []
    for key, time_s, q in split_trials(read_joints_partition(path)):
        tr = clean_trial(key, time_s, q, min_frames=c.min_frames, max_gap_frames=c.max_gap_frames,
                         flat_tol_rad=c.flat_tol_rad)
        if isinstance(tr, JointTrial):
            trials.append(tr)
        else:
            rejected.append(tr)
    return trials, rejected


def _check_trials(partitions: list[Path], cleaned: CleanedTrials, c: NormalizeConfig,
                  rejections: Rejections) -> tuple[int, dict[TrialKey, float]]:
    """Pass 1: read and check every trial once, subject by subject, into ``cleaned``; the trial count and durations."""
    durations: dict[TrialKey, float] = {}
    n_in = 0
    for path in partitions:
        trials, rejected = _clean_partition(path, c)
        cleaned.add(trials)
        n_in += len(trials) + len(rejected)
        durations.update((tr.key, tr.duration_s) for tr in trials)
        for r in rejected:
            rejections.add(r.key, r.reason, r.detail)
    return n_in, durations


def run(cfg: Config, ctx: RunContext) -> None:
    """Normalise every trial of the joint tables, a few subjects at a time, and write the outputs."""
    c = cfg.normalize
    folder = joints_folder(ctx.stage_dir("identify"))
    start = time.perf_counter()
    partitions = joints_partitions(ctx.stage_dir("identify"))
    rejections = Rejections("normalize")
    with CleanedTrials(ctx.out_dir / CLEANED_DIR) as cleaned:
        n_in, durations = _check_trials(partitions, cleaned, c, rejections)
        if not n_in:
            raise DataError(f"{folder}: no trials")
        # The references depend on the durations alone; then only their own samples are read back.
        chosen = choose_references(durations, c)
        by_key = cleaned.trials(set(chosen.values()))
        references = reference_trials = {group: by_key[key] for group, key in chosen.items()}
        t_norm = np.linspace(0.0, 1.0, c.n_samples)
        for _ in range(c.reference_iterations):
            means = ReferenceMeans()
            for batch in cleaned.batches(BATCH_TRIALS):
                means.add(align_trials(batch, references, c), c)
            references = means.references(references, t_norm)
        # Pass 2: align batch by batch, each batch written as it is done.
        keys: list[TrialKey] = []
        movement_warp: list[TrialKey] = []
        stretch_parts: list[FloatArray] = []
        shift_parts: list[FloatArray] = []
        rms_parts: list[FloatArray] = []
        with normalized_writer(ctx.out_dir) as sink:
            for batch in cleaned.batches(BATCH_TRIALS):
                result = align_trials(batch, references, c)
                for r in result.rejected:
                    rejections.add(r.key, r.reason, r.detail)
                sink.write(NormalizedCurves(keys=result.keys, t_norm=result.t_norm, curves=result.curves,
                                            stretch=result.stretch, shift_s=result.shift_s,
                                            reference_duration_s=result.reference_duration_s, rms_rad=result.rms_rad))
                keys.extend(result.keys)
                movement_warp.extend(result.movement_warp_keys)
                stretch_parts.append(result.stretch)
                shift_parts.append(result.shift_s)
                rms_parts.append(result.rms_rad)
            rejected_path = rejections.write(ctx.out_dir)
            if rejections:
                log.warning("normalize: %d of %d trials rejected %s (see %s)", len(rejections), n_in,
                            rejections.counts(), rejected_path.name)
            if not keys:
                raise StageFailed(f"normalize: every trial of {folder} was rejected; see {rejected_path.name} "
                                  "in the run folder")
        logged = select_trials(keys, cfg.rerun.trials, cfg.rerun.sample_size) if cfg.rerun.enabled else []
        logged_raw = cleaned.trials(set(logged))
    stretch, shift, rms = np.concatenate(stretch_parts), np.concatenate(shift_parts), np.concatenate(rms_parts)
    summary = {
        "method": c.method,
        "reference": c.reference,
        "n_trials_in": n_in,
        "n_trials_out": len(keys),
        "rejected": rejections.counts(),
        "movement_warp": [list(k) for k in movement_warp],
        "references": {g: list(k) for g, k in chosen.items()},
        "stretch": {"min": float(stretch.min()), "median": float(np.median(stretch)), "max": float(stretch.max())},
        "shift_s": {"min": float(shift.min()), "median": float(np.median(shift)), "max": float(shift.max())},
        "rms_rad_median": float(np.nanmedian(rms)) if np.isfinite(rms).any() else None,
    }
    write_json(summary, ctx.run_dir / "normalize_summary.json")
    log.info(
        "normalize: %d trials (%s, reference %s) in %.2f s; stretch %.2f-%.2f",
        len(keys), c.method, c.reference, time.perf_counter() - start, stretch.min(), stretch.max(),
    )
    if movement_warp:
        log.info("normalize: %d trial(s) whose eq. 4 fit was unusable (no interior minimum, or its window off the "
                 "trial) took the movement span warp: %s",
                 len(movement_warp), ", ".join(str(k) for k in movement_warp))
    if cfg.rerun.enabled:
        from pipeline.stages.normalize.recording import log_normalize_recording

        normalized = read_normalized(ctx.out_dir, subjects=sorted({k.subject for k in logged}))
        rows = [{k: i for i, k in enumerate(normalized.keys)}[k] for k in logged]
        log_normalize_recording(ctx.run_dir / "normalize.rrd", logged_raw, logged, normalized.t_norm,
                                normalized.curves[rows], normalized.reference_duration_s[rows], reference_trials)


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all normalize makes."""
