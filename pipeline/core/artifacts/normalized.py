"""The normalised trials (eq. 4): what the normalize stage writes and the fpca stage reads.

On disk, ``data/processed/<dataset>/normalized.parquet``, one row per trial and
sample of the common grid (:data:`NORMALIZED_SCHEMA`):

* ``subject, task, rep`` (the trial key), ``sample`` (0..n_samples-1),
  ``t_norm`` (normalised time in [0, 1]), ``q1..q7`` (rad);
* per trial, repeated on each of its rows: ``stretch`` (eq. 4's S_i),
  ``shift_s`` (T_i, s), ``reference_duration_s`` (the duration of the reference
  the trial was aligned to, s: ``t_norm * reference_duration_s`` is reference
  time) and ``rms_rad`` (eq. 4's RMS residual; NaN for dtw/elastic).

Trials are in key order; row groups hold 500 trials (written as they fill,
:func:`normalized_writer`; read one at a time, :func:`read_normalized`). The
manifest ``normalized.parquet.manifest.json`` lies beside it.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.artifacts.manifest import Manifest, check_rows, read_manifest, write_manifest
from pipeline.core.io.files import TableSink, parquet_sink, read_table
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import DataError, MissingInputError
from pipeline.core.vocabulary.trials import TRIAL_FIELDS, TRIAL_KEYS, TrialKey, key_columns
from pipeline.core.vocabulary.types import FloatArray

ARTIFACT = "normalized"
NORMALIZED_FILE = "normalized.parquet"
FORMAT_VERSION = 1
PRODUCER = "normalize"

#: Trials per row group (the writer holds at most one, the reader one at a time).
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

    def per_trial(values: FloatArray) -> FloatArray:
        return np.repeat(np.asarray(values, dtype=float), k)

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


class NormalizedSink:
    """Receives normalised trials batch by batch, in key order, while the normalize stage runs.

    See :func:`normalized_writer`.

    Rows go to the file in row groups of :data:`TRIALS_PER_ROW_GROUP` trials as
    soon as a group is full, so at most one row group is held, whatever the
    trial count; the file has the same bytes as one written whole.
    """

    def __init__(self, sink: TableSink, path: Path) -> None:
        self._sink = sink
        self._path = path
        self._pending: list[pa.Table] = []
        self._pending_trials = 0
        self._n_samples: int | None = None
        self._last: TrialKey | None = None
        self.rows_per_subject: dict[str, int] = {}

    def write(self, data: NormalizedCurves) -> None:
        """Append trials that follow every trial written so far in key order."""
        if not data.keys:
            return
        k = data.t_norm.size
        if self._n_samples is not None and k != self._n_samples:
            raise ValueError(f"{self._path}: a batch of {k} samples per trial after batches of {self._n_samples}")
        if self._last is not None and data.keys[0] <= self._last or any(b <= a for a, b in pairwise(data.keys)):
            raise ValueError(f"{self._path}: trials must be written in key order (after {self._last}: {data.keys[0]})")
        self._n_samples, self._last = k, data.keys[-1]
        for key in data.keys:
            self.rows_per_subject[str(key.subject)] = self.rows_per_subject.get(str(key.subject), 0) + k
        self._pending.append(normalized_table(data))
        self._pending_trials += len(data.keys)
        while self._pending_trials >= TRIALS_PER_ROW_GROUP:
            self._flush(TRIALS_PER_ROW_GROUP)

    def _flush(self, n_trials: int) -> None:
        """Write the first ``n_trials`` pending trials as one row group."""
        assert self._n_samples is not None  # set by the first write, which is what made trials pending
        rows = n_trials * self._n_samples
        # One chunk per column, as a table written whole would hand the writer.
        pending = pa.concat_tables(self._pending)
        self._sink.write(pending.slice(0, rows).combine_chunks())
        rest = pending.slice(rows)
        self._pending = [rest.combine_chunks()] if rest.num_rows else []
        self._pending_trials -= n_trials

    def close(self) -> None:
        """Write the trials still pending (the last, shorter row group)."""
        if self._pending_trials:
            self._flush(self._pending_trials)

    @property
    def rows(self) -> int:
        """Rows written to the file so far (pending trials not included)."""
        return self._sink.rows


@contextmanager
def normalized_writer(processed_dir: Path) -> Iterator[NormalizedSink]:
    """Write ``normalized.parquet`` batch by batch (atomically), then its manifest.

    On an exception nothing is renamed into place and no manifest is written.
    """
    path = normalized_path(processed_dir)
    with parquet_sink(path, NORMALIZED_SCHEMA) as sink:
        out = NormalizedSink(sink, path)
        yield out
        out.close()
    rows_per_subject = dict(sorted(out.rows_per_subject.items(), key=lambda kv: int(kv[0])))
    write_manifest(path, Manifest(ARTIFACT, FORMAT_VERSION, PRODUCER, rows=out.rows, rows_per_subject=rows_per_subject))


def write_normalized(data: NormalizedCurves, processed_dir: Path) -> Path:
    """Write ``normalized.parquet`` (atomically) and its manifest; returns its path."""
    with normalized_writer(processed_dir) as sink:
        sink.write(data)
    return normalized_path(processed_dir)


#: Columns of one value per trial.
PER_TRIAL = ("stretch", "shift_s", "reference_duration_s", "rms_rad")


def read_normalized(processed_dir: Path, subjects: Collection[int] | None = None,
                    tasks: Collection[int] | None = None) -> NormalizedCurves:
    """Read ``<processed>/normalized.parquet`` back as arrays (trials in key order), optionally only some trials.

    The file is read one row group at a time and only the selected trials
    (``subjects`` x ``tasks``; None: all) are kept, in arrays sized for them
    up front: the curves of the selection are the one thing held.

    Raises
    ------
    MissingInputError
        If it is absent (naming the normalize stage).
    DataError
        If its manifest is missing or disagrees, a trial lacks samples, or a
        joint angle is not finite.
    """
    path = normalized_path(processed_dir)
    if not path.exists():
        raise MissingInputError(f"missing input {path}; run `python -m pipeline +stage={PRODUCER}` first")
    manifest = read_manifest(path, ARTIFACT, FORMAT_VERSION, PRODUCER)
    try:
        file = pq.ParquetFile(path)
        schema = file.schema_arrow
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    missing = [c for c in NORMALIZED_SCHEMA.names if c not in schema.names]
    if missing:
        raise DataError(f"{path} lacks column(s) {missing}; it has {schema.names}")
    if file.metadata.num_rows != manifest.rows:
        raise DataError(f"{path}: {file.metadata.num_rows} rows, its manifest says {manifest.rows}; "
                        f"rerun `python -m pipeline +stage={PRODUCER}`")

    def row_group(i: int, columns: Sequence[str]) -> pa.Table:
        try:
            return file.read_row_group(i, columns=list(columns))
        except (pa.ArrowInvalid, OSError) as exc:
            raise DataError(f"cannot read {path}: {exc}") from exc

    def wanted(subject: np.ndarray, task: np.ndarray) -> np.ndarray:
        keep = np.ones(subject.shape, dtype=bool)
        if subjects is not None:
            keep &= np.isin(subject, np.fromiter(subjects, dtype=np.int64))
        if tasks is not None:
            keep &= np.isin(task, np.fromiter(tasks, dtype=np.int64))
        return keep

    # First pass, key columns only: the layout (each trial k consecutive samples 0..k-1, trials in
    # key order) and how many trials the selection keeps.
    n_groups = file.metadata.num_row_groups
    k, n_keep, last = None, 0, None
    for g in range(n_groups):
        table = row_group(g, (*TRIAL_KEYS, "sample"))
        if table.num_rows == 0:
            continue
        sample = table.column("sample").to_numpy()
        keys = np.stack([table.column(c).to_numpy().astype(np.int64) for c in TRIAL_KEYS], axis=1)
        if k is None:
            k = int(np.argmax(sample[1:] == 0)) + 1 if np.any(sample[1:] == 0) else sample.size
        if not _trials_in_order(keys, sample, k, last):
            return _read_sorted(path, manifest, subjects, tasks)
        last = tuple(keys[-1])
        n_keep += int(wanted(keys[::k, 0], keys[::k, 1]).sum())
    if k is None:
        raise DataError(f"{path}: no trials; rerun `python -m pipeline +stage={PRODUCER}`")
    curves = np.empty((n_keep, k, N_JOINTS))
    per_trial = {name: np.empty(n_keep) for name in PER_TRIAL}
    kept_keys: list[TrialKey] = []
    t_norm = None
    for g in range(n_groups):
        table = row_group(g, NORMALIZED_SCHEMA.names)
        if table.num_rows == 0:
            continue
        keys = np.stack([table.column(c).to_numpy().astype(np.int64) for c in TRIAL_KEYS], axis=1)[::k]
        sel = np.flatnonzero(wanted(keys[:, 0], keys[:, 1]))
        if t_norm is None:
            t_norm = table.column("t_norm").to_numpy()[:k].copy()
        if sel.size == 0:
            continue
        at = len(kept_keys)
        n = keys.shape[0]
        for j, q in enumerate(JOINT_COLUMNS):
            curves[at:at + sel.size, :, j] = table.column(q).to_numpy().reshape(n, k)[sel]
        for name in PER_TRIAL:
            per_trial[name][at:at + sel.size] = table.column(name).to_numpy(zero_copy_only=False).reshape(n, k)[sel, 0]
        kept_keys.extend(TrialKey(*(int(v) for v in row)) for row in keys[sel])
    _check_finite(path, kept_keys, curves)
    assert t_norm is not None  # k is set, so some row group held rows
    return NormalizedCurves(keys=kept_keys, t_norm=t_norm, curves=curves, **per_trial)


def _trials_in_order(keys: np.ndarray, sample: np.ndarray, k: int, last: tuple[int, ...] | None) -> bool:
    """The rows (keys (n, 3), sample (n,)) are whole trials of ``k`` samples 0..k-1, trials in increasing key order."""
    n = sample.size
    if n % k:
        return False
    trials = keys.reshape(n // k, k, 3)
    if np.any(trials != trials[:, :1]) or np.any(sample.reshape(n // k, k) != np.arange(k)):
        return False
    starts = trials[:, 0]
    code = starts[:, 0] * 1_000_000 + starts[:, 1] * 1_000 + starts[:, 2]
    if np.any(np.diff(code) <= 0):
        return False
    return last is None or code[0] > last[0] * 1_000_000 + last[1] * 1_000 + last[2]


def _check_finite(path: Path, keys: list[TrialKey], curves: FloatArray) -> None:
    if not np.all(np.isfinite(curves)):
        bad = [keys[i] for i in np.flatnonzero(~np.all(np.isfinite(curves), axis=(1, 2)))]
        raise DataError(f"{path}: non-finite joint angles in trial(s) {[tuple(k) for k in bad[:5]]}")


def _read_sorted(path: Path, manifest: Manifest, subjects: Collection[int] | None,
                 tasks: Collection[int] | None) -> NormalizedCurves:
    """A file whose rows are not trial by trial in key order (not the normalize stage's): read whole and sorted."""
    table = read_table(path, producer=PRODUCER, required=NORMALIZED_SCHEMA.names)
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
    sel = np.ones(n, dtype=bool)
    if subjects is not None:
        sel &= np.isin(keys[:, 0, 0], list(subjects))
    if tasks is not None:
        sel &= np.isin(keys[:, 0, 1], list(tasks))
    t_norm = table.column("t_norm").to_numpy()[:k].copy()
    curves = np.stack([table.column(q).to_numpy() for q in JOINT_COLUMNS], axis=1).reshape(n, k, N_JOINTS)[sel]
    kept = [TrialKey(*(int(v) for v in row)) for row in keys[sel, 0]]
    _check_finite(path, kept, curves)

    def per_trial(name: str) -> FloatArray:
        values: FloatArray = table.column(name).to_numpy(zero_copy_only=False).reshape(n, k)[sel, 0].astype(float)
        return values

    return NormalizedCurves(keys=kept, t_norm=t_norm, curves=curves, **{name: per_trial(name) for name in PER_TRIAL})
