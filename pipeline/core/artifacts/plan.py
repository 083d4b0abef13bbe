"""The plan results: what the plan stage writes and its sweep summary gathers.

On disk, in ``<run dir>/plan/`` (and ``<sweep dir>/plan_summary/``), each with
its ``.manifest.json``:

* ``results.parquet``: one row per scenario and variant
  (:data:`RESULTS_SCHEMA`; a row is a :class:`PlanResult`);
* ``trajectories.parquet``: the sampled free (variant ``free``) and planned
  motions, joint angles (rad) and arm points (mm, chest-plate frame) per
  sample (:data:`TRAJECTORIES_SCHEMA`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, fields
from pathlib import Path

import pandas as pd
import pyarrow as pa

from pipeline.core.artifacts.manifest import check_rows, describe, read_manifest, write_manifest
from pipeline.core.io.files import read_table, write_table
from pipeline.core.motion.records import PlanResult as PlanResult  # re-exported: the record of a results row
from pipeline.core.vocabulary.columns import JOINT_COLUMNS, POSITION_COLUMNS

PLAN_FOLDER = "plan"
RESULTS_FILE = "results.parquet"
TRAJECTORIES_FILE = "trajectories.parquet"
FORMAT_VERSION = 1
PRODUCER = "plan"

RESULTS_SCHEMA = pa.schema(
    [
        pa.field("task", pa.string()),
        pa.field("n_obstacles", pa.int8()),
        pa.field("placement", pa.string()),
        pa.field("variant", pa.string()),
        pa.field("status", pa.string()),  # ok | failed
        pa.field("message", pa.string()),
        pa.field("success", pa.bool_()),  # cleared, start/goal within tolerance, within D_q
        pa.field("M", pa.int8()),  # components enrolled (0 when not planned)
        pa.field("start_error_rad", pa.float64()),  # max |q(0) - q0| over joints
        pa.field("goal_error_rad", pa.float64()),  # max |q(T) - q_fin| over joints
        pa.field("obstacles", pa.list_(pa.list_(pa.float64()))),  # [x_mm, y_mm, z_mm, radius_mm] as planned
        pa.field("obstacles_table", pa.list_(pa.list_(pa.float64()))),  # Table 2 spheres before placement
        pa.field("min_distance_mm", pa.list_(pa.float64())),  # per obstacle, with avoidance
        pa.field("min_distance_free_mm", pa.list_(pa.float64())),  # per obstacle, free motion (no avoidance)
        pa.field("cleared", pa.bool_()),  # every min_distance_mm > radius
        pa.field("free_hits", pa.bool_()),  # some min_distance_free_mm < radius
        pa.field("within_joint_limits", pa.bool_()),
        pa.field("cost_by_M", pa.list_(pa.float64())),  # cost (17) after M = 1, 2, ... (rad^2)
        pa.field("cost_M0", pa.float64()),  # cost of the q_bar-only trajectory
        pa.field("first_component_share", pa.float64()),  # (r0 - r1) / (r0 - r_final)
        pa.field("stop_reason", pa.string()),
        pa.field("runtime_s", pa.float64()),  # closed form + Algorithm 1
        pa.field("n_evaluations", pa.int32()),  # cost/gradient evaluations
        pa.field("cost_global", pa.float64()),  # multistart search (NaN when off)
        pa.field("runtime_global_s", pa.float64()),
        pa.field("fallback_joints", pa.list_(pa.int8())),  # joints whose S_1(1) - S_1(0) was ~0
        pa.field("closed_form_exact", pa.bool_()),
        pa.field("duration_s", pa.float64()),
        pa.field("basis_window", pa.list_(pa.float64())),  # [a, b] of the basis time the motion spans
        pa.field("time_warp", pa.string()),  # linear | minjerk: how the motion's time maps onto the window
        pa.field("jerk_norm_rad", pa.float64()),  # paper-style, 1 ms time base (pipeline.core.motion.humanlike)
        pa.field("jerk_integral_rad2_s5", pa.float64()),
        pa.field("dimensionless_jerk", pa.float64()),
        pa.field("log_dimensionless_jerk", pa.float64()),
        pa.field("sparc", pa.float64()),
        pa.field("speed_peaks", pa.list_(pa.int8())),  # per joint
        pa.field("min_jerk_r2", pa.list_(pa.float64())),  # per joint
        pa.field("speed_min_jerk_r2", pa.float64()),
        pa.field("start_speed_rad_s", pa.float64()),  # max |q'| over joints at t = 0
        pa.field("end_speed_rad_s", pa.float64()),  # ... at t = t'_fin
        pa.field("peak_speed_rad_s", pa.float64()),  # max |q'| over joints and time
        pa.field("min_duration_s", pa.float64()),  # shortest t'_fin of the same path within the speed/acc limits
    ]
)

#: Schema of ``trajectories.parquet``: the scenario and variant, the sample and its time (s), ``q1..q7`` (rad)
#: and the arm points' ``<point>_<x|y|z>_mm`` columns (shoulder, elbow, wrist, hand; chest-plate frame).
TRAJECTORIES_SCHEMA = pa.schema(
    [pa.field("task", pa.string()), pa.field("n_obstacles", pa.int8()), pa.field("placement", pa.string()),
     pa.field("variant", pa.string()), pa.field("sample", pa.int32()), pa.field("time_s", pa.float64())]
    + [pa.field(q, pa.float64()) for q in JOINT_COLUMNS]
    + [pa.field(c, pa.float64()) for c in POSITION_COLUMNS]
)


# The record is the schema's row: keep the two in step.
if tuple(f.name for f in fields(PlanResult)) != tuple(RESULTS_SCHEMA.names):
    raise ImportError("PlanResult's fields are not RESULTS_SCHEMA's columns")


def plan_folder(run_dir: Path) -> Path:
    """``<run dir>/plan``: where a run's plan artifacts live."""
    return Path(run_dir) / PLAN_FOLDER


def results_path(folder: Path) -> Path:
    """``<folder>/results.parquet``."""
    return Path(folder) / RESULTS_FILE


def trajectories_path(folder: Path) -> Path:
    """``<folder>/trajectories.parquet``."""
    return Path(folder) / TRAJECTORIES_FILE


def results_table(records: Sequence[PlanResult]) -> pa.Table:
    """Result records as an Arrow table with :data:`RESULTS_SCHEMA`."""
    return pa.Table.from_pylist([asdict(r) for r in records], schema=RESULTS_SCHEMA)


def trajectories_table(frames: Sequence[pd.DataFrame]) -> pa.Table:
    """Sampled trajectories (frames with the columns of :data:`TRAJECTORIES_SCHEMA`) as one Arrow table."""
    frames = [f for f in frames if len(f)]
    if not frames:
        return TRAJECTORIES_SCHEMA.empty_table()
    return pa.Table.from_pandas(pd.concat(frames, ignore_index=True), schema=TRAJECTORIES_SCHEMA, preserve_index=False)


def _write(table: pa.Table, path: Path, artifact: str) -> Path:
    write_table(table, path)
    write_manifest(path, describe(artifact, FORMAT_VERSION, PRODUCER, table))
    return path


def write_results(records: Sequence[PlanResult], folder: Path) -> pa.Table:
    """Write ``results.parquet`` (and its manifest) into ``folder`` atomically; returns the table written."""
    table = results_table(records)
    _write(table, results_path(folder), "plan_results")
    return table


def write_trajectories(table: pa.Table, folder: Path) -> Path:
    """Write a :func:`trajectories_table` as ``trajectories.parquet`` (and its manifest) into ``folder``."""
    return _write(table, trajectories_path(folder), "plan_trajectories")


def _read(path: Path, schema: pa.Schema, artifact: str) -> pa.Table:
    table = read_table(path, producer=PRODUCER, required=schema.names)
    check_rows(path, read_manifest(path, artifact, FORMAT_VERSION, PRODUCER), table)
    return table


def read_results(folder: Path) -> list[PlanResult]:
    """The records of ``<folder>/results.parquet``, checked against its manifest."""
    table = _read(results_path(folder), RESULTS_SCHEMA, "plan_results")
    return [PlanResult(**row) for row in table.select(RESULTS_SCHEMA.names).to_pylist()]


def read_trajectories(folder: Path) -> pd.DataFrame:
    """``<folder>/trajectories.parquet``, checked against its manifest.

    Returns
    -------
    DataFrame
        One row per sample: ``task``, ``n_obstacles``, ``placement``,
        ``variant`` (``free`` or a planned variant), ``sample``, ``time_s`` (s),
        ``q1..q7`` (rad) and :data:`POSITION_COLUMNS` (mm).
    """
    return _read(trajectories_path(folder), TRAJECTORIES_SCHEMA, "plan_trajectories").to_pandas()
