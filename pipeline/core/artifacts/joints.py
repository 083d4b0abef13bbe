"""Identified joint angles (eq. 3): what the identify stage writes and normalize reads.

On disk, in ``data/processed/<dataset>/``:

* ``joints/subject-NN.parquet``: one partition per subject, schema
  :data:`JOINTS`: ``subject, task, rep, frame, time_s, q1..q7`` (rad, never
  NaN), ``n_markers`` used in the frame's update, ``quality_flags`` (the
  bits ``FLAG_*`` of :mod:`pipeline.core.vocabulary.columns`) and ``ok``
  (False where :data:`~pipeline.core.vocabulary.columns.FLAG_NO_MARKER` is
  set); ``pyarrow.parquet.read_table(".../joints")`` reads them all;
* ``joints.manifest.json``: the partitions and their row counts;
* ``identify_trials.parquet``: per trial, the identification's quality
  (schema :data:`TRIALS`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.core.artifacts.manifest import Manifest, check_rows, describe, read_manifest, write_manifest
from pipeline.core.io.files import atomic_path, read_table, write_table
from pipeline.core.vocabulary.columns import FLAG_NO_MARKER, JOINT_COLUMNS
from pipeline.core.vocabulary.errors import DataError, MissingInputError
from pipeline.core.vocabulary.trials import TRIAL_FIELDS, TRIAL_KEYS, key_columns
from pipeline.core.vocabulary.types import FloatArray

ARTIFACT = "joints"
FORMAT_VERSION = 1
PRODUCER = "identify"
JOINTS_DIR = "joints"
TRIALS_FILE = "identify_trials.parquet"

#: Schema of every partition of ``joints/``.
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

#: Columns every partition must have.
REQUIRED_COLUMNS = (*TRIAL_KEYS, "frame", "time_s", *JOINT_COLUMNS)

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
        pa.field("gate_mm", pa.float64(), nullable=False),  # the trial's gate, adapted to its marker noise
        pa.field("n_no_marker_frames", pa.int32(), nullable=False),
        pa.field("n_support_missing_frames", pa.int32(), nullable=False),
        pa.field("n_clamped_frames", pa.int32(), nullable=False),
        pa.field("n_uncertain_frames", pa.int32(), nullable=False),
        pa.field("n_chest_missing_frames", pa.int32(), nullable=False),
        pa.field("n_chest_interpolated_frames", pa.int32(), nullable=False),  # chest pose bridged across a gap
        pa.field("accepted", pa.bool_(), nullable=False),
    ]
)


def joints_table(keys: Sequence[Sequence[int]], n_frames: np.ndarray, time_s: FloatArray, q_rad: FloatArray,
                 n_markers: np.ndarray, flags: np.ndarray) -> pa.Table:
    """The partition rows of some trials (schema :data:`JOINTS`).

    Parameters
    ----------
    keys : sequence of (subject, task, rep), length n
    n_frames : array of int, shape (n,)
        Frames of each trial.
    time_s : array, shape (N,)
        Sample times, trials stacked (N = n_frames.sum()).
    q_rad : array, shape (N, 7)
    n_markers : array of int, shape (N,)
        Markers used in each frame's update.
    flags : array of uint8, shape (N,)
        Quality bits; ``ok`` is derived from :data:`FLAG_NO_MARKER`.
    """
    frame = np.concatenate([np.arange(n, dtype=np.int32) for n in n_frames])
    columns = {
        **key_columns(keys, repeat=np.asarray(n_frames)),
        "frame": frame, "time_s": time_s,
        **{name: q_rad[:, j] for j, name in enumerate(JOINT_COLUMNS)},
        "n_markers": n_markers.astype(np.int8), "quality_flags": flags,
        "ok": (flags & FLAG_NO_MARKER) == 0,
    }
    return pa.table(columns, schema=JOINTS)


def write_joints_table(processed_dir: Path, table: pa.Table) -> Path:
    """Write a whole joint-angle table as ``joints/`` (one partition per subject) with its manifest."""
    subjects = np.unique(table.column("subject").to_numpy())
    with joints_writer(processed_dir) as sink:
        for s in subjects:
            sink.write(int(s), table.filter(pc.equal(table.column("subject"), s)))
    return joints_folder(processed_dir)


def joints_folder(processed_dir: Path) -> Path:
    """``<processed>/joints``."""
    return processed_dir / JOINTS_DIR


def partition_name(subject: int) -> str:
    """File name of one subject's partition."""
    return f"subject-{subject:02d}.parquet"


class JointsSink:
    """Receives the per-subject partitions while the identify stage runs (see :func:`joints_writer`)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.partitions: dict[str, int] = {}
        self.rows_per_subject: dict[str, int] = {}

    def write(self, subject: int, table: pa.Table) -> None:
        """Write one subject's joint angles.

        Identified angles have the schema :data:`JOINTS`; joint angles from
        elsewhere (a synthetic dataset's truth, another lab's own angles) need
        at least :data:`REQUIRED_COLUMNS`.
        """
        name = partition_name(subject)
        missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
        if missing:
            raise DataError(f"{self.folder / name}: joint angles lack column(s) {missing}")
        write_table(table.cast(JOINTS) if table.column_names == JOINTS.names else table, self.folder / name)
        self.partitions[name] = table.num_rows
        self.rows_per_subject[str(subject)] = table.num_rows


@contextmanager
def joints_writer(processed_dir: Path) -> Iterator[JointsSink]:
    """Write ``joints/`` atomically: partitions go to a temporary folder renamed into place on success.

    On an exception (or when no partition was written, which raises
    :class:`DataError`) the previous ``joints/`` is left untouched.
    """
    folder = joints_folder(processed_dir)
    with atomic_path(folder) as tmp:
        tmp.mkdir(parents=True)
        sink = JointsSink(tmp)
        yield sink
        if not sink.partitions:
            raise DataError(f"{folder}: no subject's joint angles to write")
    manifest = Manifest(ARTIFACT, FORMAT_VERSION, PRODUCER, rows=sum(sink.partitions.values()),
                        rows_per_subject=dict(sorted(sink.rows_per_subject.items(), key=lambda kv: int(kv[0]))),
                        partitions=dict(sorted(sink.partitions.items())))
    write_manifest(folder, manifest)


def _partition_order(name: str) -> tuple[int, str]:
    """Sort key of a partition file: by subject number (``subject-9`` before ``subject-10``), then name."""
    digits = "".join(ch for ch in name if ch.isdigit())
    return (int(digits) if digits else -1, name)


def joints_partitions(processed_dir: Path) -> list[Path]:
    """The partitions of ``joints/``, in subject order, checked against the manifest before any is read.

    Every partition the manifest lists must be there and hold the rows it
    promises (read from the Parquet footers only), and no other file may be
    in the folder.

    Raises
    ------
    MissingInputError
        If ``joints/`` is absent (names the identify stage).
    DataError
        If a partition listed in the manifest is missing, truncated or has
        other row counts, a file is not listed, or the format version differs.
    """
    folder = joints_folder(processed_dir)
    if not folder.exists():
        raise MissingInputError(f"missing input {folder}; run `python -m pipeline +stage={PRODUCER}` first")
    manifest = read_manifest(folder, ARTIFACT, FORMAT_VERSION, PRODUCER)
    present = sorted((p.name for p in folder.glob("*.parquet")), key=_partition_order)
    missing = sorted(set(manifest.partitions) - set(present))
    if missing:
        raise DataError(f"{folder}: partition(s) {missing} missing; rerun `python -m pipeline +stage={PRODUCER}`")
    extra = sorted(set(present) - set(manifest.partitions))
    if extra:
        raise DataError(f"{folder}: file(s) {extra} not written by the last identify run; "
                        "remove them or rerun identify")
    for name in present:
        try:
            rows = pq.ParquetFile(folder / name).metadata.num_rows
        except (OSError, pa.ArrowException) as exc:
            raise DataError(f"cannot read {folder / name}: {exc}; "
                            f"rerun `python -m pipeline +stage={PRODUCER}`") from None
        if rows != manifest.partitions[name]:
            raise DataError(f"{folder / name}: {rows} rows, its manifest says {manifest.partitions[name]}; "
                            f"rerun `python -m pipeline +stage={PRODUCER}`")
    return [folder / name for name in present]


def read_joints_partition(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """One partition of ``joints/`` (one subject), checked against the folder's manifest."""
    folder = path.parent
    manifest = read_manifest(folder, ARTIFACT, FORMAT_VERSION, PRODUCER)
    required = [c for c in REQUIRED_COLUMNS if columns is None or c in columns]
    table = read_table(path, producer=PRODUCER, columns=columns, required=required)
    check_rows(folder, manifest, table, partition=path.name)
    return table


def iter_joints(processed_dir: Path, columns: Sequence[str] | None = None) -> Iterator[pa.Table]:
    """The partitions of ``joints/`` one subject at a time, in subject order.

    :func:`joints_partitions` checks them all against the manifest first.
    """
    for path in joints_partitions(processed_dir):
        yield read_joints_partition(path, columns)


def read_joints(processed_dir: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """Every partition of ``joints/`` as one table, in subject order, each checked against the manifest.

    Holds every subject at once: a stage streams them with :func:`iter_joints`.

    Raises
    ------
    MissingInputError
        If ``joints/`` is absent (names the identify stage).
    DataError
        If a partition listed in the manifest is missing or has other row
        counts, a file is not listed, or the format version differs.
    """
    return pa.concat_tables(list(iter_joints(processed_dir, columns)))


def write_trial_quality(rows: Sequence[Any], processed_dir: Path) -> pa.Table:
    """Write ``identify_trials.parquet`` and its manifest; ``rows`` are dataclasses with the :data:`TRIALS` fields."""
    records = [asdict(r) for r in rows]
    if records and set(records[0]) != set(TRIALS.names):
        raise ValueError(f"trial quality rows have fields {sorted(records[0])}, the schema {TRIALS.names}")
    table = pa.Table.from_pylist(records, schema=TRIALS)
    path = processed_dir / TRIALS_FILE
    write_table(table, path)
    write_manifest(path, describe("identify_trials", FORMAT_VERSION, PRODUCER, table))
    return table
