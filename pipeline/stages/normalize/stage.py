"""The normalize stage: every trial onto a common normalised-time grid (eq. 4).

Reads ``<processed>/joints/`` (identify stage), writes

* ``<processed>/normalized.parquet``: ``subject, task, rep, sample, t_norm,
  q1..q7`` (rad) and per trial ``stretch`` (S_i), ``shift_s`` (T_i, s),
  ``reference_duration_s`` (the reference's duration, s: ``t_norm *
  reference_duration_s`` is reference time) and ``rms_rad`` (eq. 4's RMS
  residual; NaN for dtw/elastic);
* ``<processed>/normalize_rejected.parquet``: ``subject, task, rep, reason,
  detail`` for every trial left out (too short, flat, NaN samples, warp out
  of range);
* ``<run>/normalize_summary.json`` and ``<run>/normalize.rrd``.

Every trial of the dataset is normalised (the analysis selection,
``dataset.task_class`` / ``exclude_subjects``, is applied by the fpca stage),
so one ``normalized.parquet`` serves every sweep job.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.core.context import RunContext
from pipeline.core.errors import DataError, StageFailed
from pipeline.core.io import read_table, write_json, write_table
from pipeline.core.schemas import JOINT_COLUMNS, TRIAL_FIELDS, TRIAL_KEYS
from pipeline.stages.normalize.joint_trials import Rejections, clean_trial, split_trials
from pipeline.stages.normalize.time_warping import NormalizedTrials, normalize_trials

log = logging.getLogger(__name__)

NORMALIZED_FILE = "normalized.parquet"
REJECTED_FILE = "normalize_rejected.parquet"

NORMALIZED_SCHEMA = pa.schema(
    TRIAL_FIELDS
    + [
        pa.field("sample", pa.int32(), nullable=False),
        pa.field("t_norm", pa.float64(), nullable=False),
    ]
    + [pa.field(q, pa.float64(), nullable=False) for q in JOINT_COLUMNS]
    + [
        pa.field("stretch", pa.float64(), nullable=False),
        pa.field("shift_s", pa.float64(), nullable=False),
        pa.field("reference_duration_s", pa.float64(), nullable=False),
        pa.field("rms_rad", pa.float64()),
    ]
)


def validate(cfg: Any) -> None:
    """Nothing beyond the typed config's own checks (:class:`pipeline.config.normalize.NormalizeConfig`)."""


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The identify stage's joint-angle tables."""
    return [ctx.processed_dir / "joints"]


def normalized_table(result: NormalizedTrials) -> pa.Table:
    """Long table (one row per trial and sample) of a normalisation result."""
    n, k = len(result.keys), result.t_norm.size
    keys = np.array(result.keys, dtype=np.int64).reshape(n, 3)
    per_trial = lambda a: np.repeat(np.asarray(a, dtype=float), k)  # noqa: E731
    cols: dict[str, Any] = {
        "subject": np.repeat(keys[:, 0], k).astype(np.int16),
        "task": np.repeat(keys[:, 1], k).astype(np.int8),
        "rep": np.repeat(keys[:, 2], k).astype(np.int8),
        "sample": np.tile(np.arange(k, dtype=np.int32), n),
        "t_norm": np.tile(result.t_norm, n),
    }
    for j, q in enumerate(JOINT_COLUMNS):
        cols[q] = result.curves[:, :, j].ravel()
    cols["stretch"] = per_trial(result.stretch)
    cols["shift_s"] = per_trial(result.shift_s)
    cols["reference_duration_s"] = per_trial(result.reference_duration_s)
    cols["rms_rad"] = per_trial(result.rms_rad)
    return pa.table(cols, schema=NORMALIZED_SCHEMA)


def read_normalized(path: Path) -> tuple[list[tuple[int, int, int]], np.ndarray, np.ndarray]:
    """Read ``normalized.parquet`` back as arrays.

    Returns
    -------
    keys : list of (subject, task, rep), sorted
    t_norm : array, shape (n_samples,)
    curves : array, shape (n_trials, n_samples, 7), rad
    """
    table = read_table(path, producer="normalize", required=[*TRIAL_KEYS, "sample", "t_norm", *JOINT_COLUMNS])
    table = table.sort_by([(c, "ascending") for c in (*TRIAL_KEYS, "sample")])
    n_rows = table.num_rows
    k = len(np.unique(table.column("sample").to_numpy()))
    if k == 0 or n_rows % k:
        raise DataError(f"{path}: {n_rows} rows is not a whole number of trials of {k} samples")
    n = n_rows // k
    keys = np.stack([table.column(c).to_numpy().astype(np.int64) for c in TRIAL_KEYS], axis=1).reshape(n, k, 3)
    if np.any(keys != keys[:, :1]):
        raise DataError(f"{path}: trials do not all have {k} samples")
    t_norm = table.column("t_norm").to_numpy()[:k].copy()
    curves = np.stack([table.column(q).to_numpy() for q in JOINT_COLUMNS], axis=1).reshape(n, k, 7)
    if not np.all(np.isfinite(curves)):
        bad = sorted({tuple(int(v) for v in keys[i, 0]) for i in np.flatnonzero(~np.all(np.isfinite(curves), axis=(1, 2)))})
        raise DataError(f"{path}: non-finite joint angles in trial(s) {bad[:5]}")
    return [tuple(int(v) for v in row) for row in keys[:, 0]], t_norm, curves


def run(cfg: Any, ctx: RunContext) -> None:
    """Read the joint tables, normalise every trial, write the outputs."""
    c = cfg.normalize
    folder = ctx.processed_dir / "joints"
    start = time.perf_counter()
    table = read_table(folder, producer="identify", required=[*TRIAL_KEYS, "frame", "time_s", *JOINT_COLUMNS])
    raw = split_trials(table)
    if not raw:
        raise DataError(f"{folder}: no trials")
    rejections = Rejections()
    trials = []
    # Plain values once: an OmegaConf attribute lookup per trial adds up.
    checks = {"min_frames": int(c.min_frames), "max_gap_frames": int(c.max_gap_frames), "flat_tol_rad": float(c.flat_tol_rad)}
    for key, time_s, q in raw:
        tr = clean_trial(key, time_s, q, rejections=rejections, **checks)
        if tr is not None:
            trials.append(tr)
    t_read = time.perf_counter() - start
    result = normalize_trials(trials, c, rejections)
    t_warp = time.perf_counter() - start - t_read
    write_table(rejections.to_table(), ctx.processed_dir / REJECTED_FILE)
    if rejections:
        log.warning("normalize: %d of %d trials rejected %s (see %s)", len(rejections), len(raw), rejections.counts(), ctx.processed_dir / REJECTED_FILE)
    if not result.keys:
        raise StageFailed(f"normalize: every trial of {folder} was rejected; see {ctx.processed_dir / REJECTED_FILE}")
    write_table(normalized_table(result), ctx.processed_dir / NORMALIZED_FILE, row_group_size=c.n_samples * 500)
    summary = {
        "method": c.method,
        "reference": c.reference,
        "n_trials_in": len(raw),
        "n_trials_out": len(result.keys),
        "rejected": rejections.counts(),
        "references": {g: list(k) for g, k in result.references.items()},
        "stretch": {"min": float(result.stretch.min()), "median": float(np.median(result.stretch)), "max": float(result.stretch.max())},
        "shift_s": {"min": float(result.shift_s.min()), "median": float(np.median(result.shift_s)), "max": float(result.shift_s.max())},
        "rms_rad_median": float(np.nanmedian(result.rms_rad)) if np.isfinite(result.rms_rad).any() else None,
        "seconds": {"read": t_read, "normalize": t_warp},
    }
    write_json(summary, ctx.run_dir / "normalize_summary.json")
    log.info(
        "normalize: %d trials (%s, reference %s) in %.2f s; stretch %.2f-%.2f",
        len(result.keys), c.method, c.reference, t_warp, result.stretch.min(), result.stretch.max(),
    )
    if cfg.rerun.enabled:
        from pipeline.stages.fpca.figures import log_normalize_recording

        log_normalize_recording(ctx.run_dir / "normalize.rrd", trials, result, cfg.rerun.trials, int(cfg.rerun.sample_size))
