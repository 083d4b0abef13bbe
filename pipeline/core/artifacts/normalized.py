"""The normalised trials (eq. 4): what the normalize stage writes and the fpca stage reads.

On disk, ``data/processed/<dataset>/normalized.parquet``, one row per trial and
sample of the common grid (:data:`NORMALIZED_SCHEMA`):

* ``subject, task, rep`` (the trial key), ``sample`` (0..n_samples-1),
  ``t_norm`` (normalised time in [0, 1]), ``q1..q7`` (rad);
* per trial, repeated on each of its rows: ``stretch`` (eq. 4's S_i),
  ``shift_s`` (T_i, s), ``reference_duration_s`` (the duration of the reference
  the trial was aligned to, s: ``t_norm * reference_duration_s`` is reference
  time) and ``rms_rad`` (eq. 4's RMS residual; NaN for dtw/elastic).

Trials are in key order; row groups hold 500 trials. The manifest
``normalized.parquet.manifest.json`` lies beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.core.arm import N_JOINTS
from pipeline.core.artifacts.manifest import check_rows, describe, read_manifest, write_manifest
from pipeline.core.errors import DataError
from pipeline.core.io import read_table, write_table
from pipeline.core.schemas import JOINT_COLUMNS
from pipeline.core.trials import TRIAL_FIELDS, TRIAL_KEYS, TrialKey, key_columns
from pipeline.core.types import FloatArray

ARTIFACT = "normalized"
NORMALIZED_FILE = "normalized.parquet"
FORMAT_VERSION = 1
PRODUCER = "normalize"

#: Trials per row group (the file is read whole; this bounds the writer's memory).
TRIALS_PER_ROW_GROUP = 500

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


@dataclass(frozen=True)
class NormalizedCurves:
    """Every normalised trial on the common grid, with its warp.

    Attributes
    ----------
    keys : list of TrialKey, length n_trials
        In key order.
    t_norm : array, shape (n_samples,)
        Normalised time in [0, 1].
    curves : array, shape (n_trials, n_samples, 7)
        Joint angles q1..q7 on ``t_norm`` (rad).
    stretch : array, shape (n_trials,)
        Eq. 4's ``S_i`` (trial seconds per reference second).
    shift_s : array, shape (n_trials,)
        Eq. 4's ``T_i`` (s).
    reference_duration_s : array, shape (n_trials,)
        Duration of the reference each trial was aligned to (s).
    rms_rad : array, shape (n_trials,)
        Eq. 4's RMS residual (rad; NaN for the dtw and elastic methods).
    """

    keys: list[TrialKey]
    t_norm: FloatArray
    curves: FloatArray
    stretch: FloatArray
    shift_s: FloatArray
    reference_duration_s: FloatArray
    rms_rad: FloatArray

    def __post_init__(self) -> None:
        n, k = len(self.keys), self.t_norm.shape[0]
        if self.curves.shape != (n, k, N_JOINTS):
            raise ValueError(f"curves must have shape ({n}, {k}, 7), got {self.curves.shape}")
        for name in ("stretch", "shift_s", "reference_duration_s", "rms_rad"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(getattr(self, name))}")


def normalized_path(processed_dir: Path) -> Path:
    """``<processed>/normalized.parquet``."""
    return processed_dir / NORMALIZED_FILE


def normalized_table(data: NormalizedCurves) -> pa.Table:
    """Long table (one row per trial and sample, :data:`NORMALIZED_SCHEMA`)."""
    n, k = len(data.keys), data.t_norm.size
    per_trial = lambda a: np.repeat(np.asarray(a, dtype=float), k)  # noqa: E731
    cols: dict[str, np.ndarray] = {
        **key_columns(data.keys, repeat=k),
        "sample": np.tile(np.arange(k, dtype=np.int32), n),
        "t_norm": np.tile(data.t_norm, n),
    }
    for j, q in enumerate(JOINT_COLUMNS):
        cols[q] = data.curves[:, :, j].ravel()
    cols["stretch"] = per_trial(data.stretch)
    cols["shift_s"] = per_trial(data.shift_s)
    cols["reference_duration_s"] = per_trial(data.reference_duration_s)
    cols["rms_rad"] = per_trial(data.rms_rad)
    return pa.table(cols, schema=NORMALIZED_SCHEMA)


def write_normalized(data: NormalizedCurves, processed_dir: Path) -> Path:
    """Write ``normalized.parquet`` (atomically) and its manifest; returns its path."""
    table = normalized_table(data)
    path = write_table(table, normalized_path(processed_dir), row_group_size=data.t_norm.size * TRIALS_PER_ROW_GROUP)
    write_manifest(path, describe(ARTIFACT, FORMAT_VERSION, PRODUCER, table))
    return path


def read_normalized(processed_dir: Path) -> NormalizedCurves:
    """Read ``<processed>/normalized.parquet`` back as arrays (trials in key order).

    Raises
    ------
    MissingInputError
        If it is absent (naming the normalize stage).
    DataError
        If its manifest is missing or disagrees, a trial lacks samples, or a
        joint angle is not finite.
    """
    path = normalized_path(processed_dir)
    table = read_table(path, producer=PRODUCER, required=NORMALIZED_SCHEMA.names)
    manifest = read_manifest(path, ARTIFACT, FORMAT_VERSION, PRODUCER)
    check_rows(path, manifest, table)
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
    curves = np.stack([table.column(q).to_numpy() for q in JOINT_COLUMNS], axis=1).reshape(n, k, N_JOINTS)
    if not np.all(np.isfinite(curves)):
        bad = sorted({tuple(int(v) for v in keys[i, 0]) for i in np.flatnonzero(~np.all(np.isfinite(curves), axis=(1, 2)))})
        raise DataError(f"{path}: non-finite joint angles in trial(s) {bad[:5]}")

    def per_trial(name: str) -> FloatArray:
        return table.column(name).to_numpy(zero_copy_only=False).reshape(n, k)[:, 0].astype(float)

    return NormalizedCurves(
        keys=[TrialKey(*(int(v) for v in row)) for row in keys[:, 0]],
        t_norm=t_norm,
        curves=curves,
        stretch=per_trial("stretch"),
        shift_s=per_trial("shift_s"),
        reference_duration_s=per_trial("reference_duration_s"),
        rms_rad=per_trial("rms_rad"),
    )
