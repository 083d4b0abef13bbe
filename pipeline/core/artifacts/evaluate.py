"""The evaluation results: what the evaluate stage writes (planned motions against held-out human motion).

On disk, in ``<run dir>/evaluate/``, each with its ``.manifest.json``:

* ``results.parquet``: one row per held-out trial, method and training
  grouping (:data:`RESULTS_SCHEMA`), including a ``human`` row per trial
  (method :data:`pipeline.config.evaluate.HUMAN`) that holds the human
  segment's own smoothness figures (its distances are 0), and the human
  floors' rows (``reference`` true: human segments made to meet the scored
  start and goal, references rather than planners);
* ``trajectories.parquet``: the sampled motions, ``method`` ``human`` for the
  human segment, at the segment's own sample times (:data:`TRAJECTORIES_SCHEMA`).

Units are in the column names: ``_deg``, ``_mm``, ``_rad``, ``_s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from numpy.typing import DTypeLike

from pipeline.core.artifacts.manifest import check_rows, describe, read_manifest, write_manifest
from pipeline.core.io.files import read_table, write_table
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.types import FloatArray

EVALUATE_FOLDER = "evaluate"
RESULTS_FILE = "results.parquet"
TRAJECTORIES_FILE = "trajectories.parquet"
FORMAT_VERSION = 3  # 2: the reference column; 3: personal_k
PRODUCER = "evaluate"

#: Per-joint RMSE columns.
JOINT_RMSE_COLUMNS = tuple(f"joint_rmse_{q}_deg" for q in JOINT_COLUMNS)

RESULTS_SCHEMA = pa.schema(
    [
        # fpca_closed_form | fpca_map | fpca_map_personal | min_jerk | linear | promp | dmp | human_repeat
        # | human_others | human
        pa.field("method", pa.string()),
        pa.field("basis", pa.string()),  # per_task | global for a learned method; "" otherwise
        pa.field("subject", pa.int32()),
        pa.field("task", pa.int32()),
        pa.field("rep", pa.int32()),
        pa.field("task_class", pa.string()),
        pa.field("fold", pa.int32()),
        pa.field("segment_start_frame", pa.int32()),  # first frame of the segment (identify's frame index)
        pa.field("segment_end_frame", pa.int32()),  # last frame (inclusive)
        pa.field("segment_end_rule", pa.string()),  # hold | dip | whole
        pa.field("duration_s", pa.float64()),
        pa.field("n_samples", pa.int32()),
        # what a learned method learnt from: task 12 | class transitive | all tasks
        pa.field("training_group", pa.string()),
        pa.field("n_training", pa.int32()),  # training segments of that group
        pa.field("status", pa.string()),  # ok | failed
        pa.field("message", pa.string()),
        pa.field("joint_rmse_deg", pa.float64()),  # RMS over samples and the 7 joints
        *[pa.field(c, pa.float64()) for c in JOINT_RMSE_COLUMNS],
        pa.field("hand_rmse_mm", pa.float64()),  # RMS hand-centre distance (subject's calibrated arm)
        pa.field("speed_correlation", pa.float64()),  # Pearson r of the joint-speed-norm profiles
        pa.field("start_error_rad", pa.float64()),  # max over joints at the first sample
        pa.field("goal_error_rad", pa.float64()),  # ... at the last sample
        pa.field("jerk_norm_rad", pa.float64()),  # pipeline.core.motion.humanlike, 1 ms time base
        pa.field("log_dimensionless_jerk", pa.float64()),
        pa.field("sparc", pa.float64()),
        pa.field("speed_peaks", pa.int32()),  # peaks of the joint-speed norm
        pa.field("reference", pa.bool_()),  # a human floor (human_repeat, human_others): scored, but not a planner
        pa.field("closest", pa.bool_()),  # the planner (and grouping) with the lowest joint_rmse_deg of the trial
        # fpca_map_personal: how many of the person's other repetitions tuned its prior; null for every other method
        pa.field("personal_k", pa.int32()),
    ]
)

TRAJECTORIES_SCHEMA = pa.schema(
    [pa.field("method", pa.string()), pa.field("basis", pa.string()), pa.field("subject", pa.int32()),
     pa.field("task", pa.int32()), pa.field("rep", pa.int32()), pa.field("sample", pa.int32()),
     pa.field("time_s", pa.float64())]
    + [pa.field(q, pa.float64()) for q in JOINT_COLUMNS]
)


def evaluate_folder(run_dir: Path) -> Path:
    """``<run dir>/evaluate``: where a run's evaluation artifacts live."""
    return Path(run_dir) / EVALUATE_FOLDER


def results_table(rows: Sequence[dict[str, Any]]) -> pa.Table:
    """Result rows (dicts with the columns of :data:`RESULTS_SCHEMA`) as an Arrow table."""
    return pa.Table.from_pylist(list(rows), schema=RESULTS_SCHEMA)


def trajectories_table(blocks: Sequence[tuple[str, str, tuple[int, int, int], FloatArray, FloatArray]]) -> pa.Table:
    """Sampled motions as one table.

    Parameters
    ----------
    blocks : sequence of (method, basis, (subject, task, rep), time_s (m,) s, q (m, 7) rad)
    """
    if not blocks:
        return TRAJECTORIES_SCHEMA.empty_table()
    sizes = np.array([len(b[3]) for b in blocks])
    block_of_row = pa.array(np.repeat(np.arange(len(blocks)), sizes))

    def rep(values: Sequence[Any], dtype: DTypeLike) -> np.ndarray | pa.Array:
        if dtype is object:  # strings: one per block, repeated by Arrow, not as Python objects per sample
            return pa.array(list(values), type=pa.string()).take(block_of_row)
        return np.repeat(np.asarray(values, dtype=dtype), sizes)

    q = np.concatenate([np.asarray(b[4], dtype=float) for b in blocks])
    columns = {
        "method": rep([b[0] for b in blocks], object), "basis": rep([b[1] for b in blocks], object),
        "subject": rep([b[2][0] for b in blocks], np.int32), "task": rep([b[2][1] for b in blocks], np.int32),
        "rep": rep([b[2][2] for b in blocks], np.int32),
        "sample": np.concatenate([np.arange(n, dtype=np.int32) for n in sizes]),
        "time_s": np.concatenate([np.asarray(b[3], dtype=float) for b in blocks]),
        **{name: q[:, j] for j, name in enumerate(JOINT_COLUMNS)},
    }
    return pa.Table.from_pydict(columns, schema=TRAJECTORIES_SCHEMA)


def _write(table: pa.Table, path: Path, artifact: str) -> Path:
    write_table(table, path)
    write_manifest(path, describe(artifact, FORMAT_VERSION, PRODUCER, table))
    return path


def write_results(table: pa.Table, folder: Path) -> Path:
    """Write ``results.parquet`` (and its manifest) into ``folder`` atomically."""
    return _write(table, Path(folder) / RESULTS_FILE, "evaluate_results")


def write_trajectories(table: pa.Table, folder: Path) -> Path:
    """Write ``trajectories.parquet`` (and its manifest) into ``folder`` atomically."""
    return _write(table, Path(folder) / TRAJECTORIES_FILE, "evaluate_trajectories")


def _read(path: Path, schema: pa.Schema, artifact: str) -> pd.DataFrame:
    table = read_table(path, producer=PRODUCER, required=schema.names)
    check_rows(path, read_manifest(path, artifact, FORMAT_VERSION, PRODUCER), table)
    return table.to_pandas()


def read_results(folder: Path) -> pd.DataFrame:
    """``<folder>/results.parquet``, checked against its manifest."""
    return _read(Path(folder) / RESULTS_FILE, RESULTS_SCHEMA, "evaluate_results")


def read_trajectories(folder: Path) -> pd.DataFrame:
    """``<folder>/trajectories.parquet``, checked against its manifest."""
    return _read(Path(folder) / TRAJECTORIES_FILE, TRAJECTORIES_SCHEMA, "evaluate_trajectories")
