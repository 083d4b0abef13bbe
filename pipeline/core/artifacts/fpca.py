"""The functional basis (eq. 5) and the trials' scores: what the fpca stage writes and the planner reads.

On disk, in ``data/processed/<dataset>/fpca/<selection tag>/`` (:func:`fpca_folder`):

* ``basis.parquet``: ``joint`` (1-7), ``component`` (0 for ``S_0``, then
  ``1..s_max``), ``sample``, ``t_norm`` (normalised time in [0, 1]), ``value``
  (rad; components have unit L2 norm on [0, 1]);
* ``variance.parquet``: ``joint``, ``component`` (1..s_max),
  ``explained_variance_ratio``;
* ``scores.parquet``: one row per trial and joint, ``subject, task, rep,
  joint, q_bar`` (eq. 6's time-averaged posture, rad) and ``alpha_1..alpha_smax``
  (eq. 5's weights, rad sqrt(normalised time)), in key then joint order.

Each file has its manifest beside it (``<file>.manifest.json``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.artifacts.manifest import Manifest, check_rows, describe, read_manifest, write_manifest
from pipeline.core.io.files import read_table, write_table
from pipeline.core.motion.records import FunctionalBasis as FunctionalBasis  # re-exported: the record read and written
from pipeline.core.motion.records import TrialScores as TrialScores  # re-exported: the record read and written
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.trials import TRIAL_FIELDS, TRIAL_KEYS, key_columns, keys_of_table

FPCA_DIR = "fpca"
BASIS_FILE = "basis.parquet"
VARIANCE_FILE = "variance.parquet"
SCORES_FILE = "scores.parquet"
FORMAT_VERSION = 1
PRODUCER = "fpca"

BASIS_SCHEMA = pa.schema(
    [
        pa.field("joint", pa.int8(), nullable=False),
        pa.field("component", pa.int8(), nullable=False),
        pa.field("sample", pa.int32(), nullable=False),
        pa.field("t_norm", pa.float64(), nullable=False),
        pa.field("value", pa.float64(), nullable=False),
    ]
)
VARIANCE_SCHEMA = pa.schema(
    [
        pa.field("joint", pa.int8(), nullable=False),
        pa.field("component", pa.int8(), nullable=False),
        pa.field("explained_variance_ratio", pa.float64(), nullable=False),
    ]
)


def scores_schema(s_max: int) -> pa.Schema:
    """Schema of ``scores.parquet`` for ``s_max`` components."""
    return pa.schema(
        TRIAL_FIELDS
        + [
            pa.field("joint", pa.int8(), nullable=False),
            pa.field("q_bar", pa.float64(), nullable=False),
        ]
        + [pa.field(f"alpha_{i}", pa.float64(), nullable=False) for i in range(1, s_max + 1)]
    )


def fpca_folder(processed_dir: Path, tag: str) -> Path:
    """``<processed>/fpca/<selection tag>``: where one selection's basis and scores live."""
    return processed_dir / FPCA_DIR / tag


def _write(table: pa.Table, path: Path, artifact: str) -> None:
    write_table(table, path)
    write_manifest(path, describe(artifact, FORMAT_VERSION, PRODUCER, table))


def _read(path: Path, artifact: str, required: list[str]) -> tuple[pa.Table, Manifest]:
    table = read_table(path, producer=PRODUCER, required=required)
    return table, read_manifest(path, artifact, FORMAT_VERSION, PRODUCER)


def write_basis(basis: FunctionalBasis, folder: Path) -> None:
    """Write ``basis.parquet`` and ``variance.parquet`` into ``folder`` (atomically), with their manifests."""
    n = basis.t_norm.shape[0]
    s_max = basis.n_components
    values = np.concatenate([basis.mean_rad[:, None, :], basis.components], axis=1)  # (7, 1+s_max, n)
    joint, component, sample = np.meshgrid(
        np.arange(1, N_JOINTS + 1), np.arange(s_max + 1), np.arange(n), indexing="ij"
    )
    table = pa.table(
        {
            "joint": joint.ravel().astype(np.int8),
            "component": component.ravel().astype(np.int8),
            "sample": sample.ravel().astype(np.int32),
            "t_norm": np.broadcast_to(basis.t_norm, values.shape).ravel(),
            "value": values.ravel(),
        },
        schema=BASIS_SCHEMA,
    )
    joint_v, comp_v = np.meshgrid(np.arange(1, N_JOINTS + 1), np.arange(1, s_max + 1), indexing="ij")
    variance = pa.table(
        {
            "joint": joint_v.ravel().astype(np.int8),
            "component": comp_v.ravel().astype(np.int8),
            "explained_variance_ratio": basis.explained_variance_ratio.ravel(),
        },
        schema=VARIANCE_SCHEMA,
    )
    _write(table, folder / BASIS_FILE, "basis")
    _write(variance, folder / VARIANCE_FILE, "variance")


def read_basis(folder: Path) -> FunctionalBasis:
    """Read a basis written by :func:`write_basis`; names the fpca stage if absent."""
    path = folder / BASIS_FILE
    table, manifest = _read(path, "basis", BASIS_SCHEMA.names)
    var, var_manifest = _read(folder / VARIANCE_FILE, "variance", VARIANCE_SCHEMA.names)
    df = table.to_pandas().sort_values(["joint", "component", "sample"])
    joints = sorted(df["joint"].unique())
    if joints != list(range(1, N_JOINTS + 1)):
        raise DataError(f"{path}: joints {joints}, expected 1..7")
    n = df["sample"].nunique()
    n_comp = df["component"].nunique()
    if len(df) != N_JOINTS * n_comp * n:
        raise DataError(f"{path}: {len(df)} rows is not 7 joints x {n_comp} components x {n} samples")
    check_rows(path, manifest, table)
    values = df["value"].to_numpy().reshape(N_JOINTS, n_comp, n)
    t_norm = df["t_norm"].to_numpy()[:n]
    vdf = var.to_pandas().sort_values(["joint", "component"])
    evr = vdf["explained_variance_ratio"].to_numpy()
    if evr.size != N_JOINTS * (n_comp - 1):
        raise DataError(f"{folder / VARIANCE_FILE}: expected {N_JOINTS * (n_comp - 1)} rows, got {evr.size}")
    check_rows(folder / VARIANCE_FILE, var_manifest, var)
    try:
        return FunctionalBasis(
            t_norm=t_norm,
            mean_rad=values[:, 0],
            components=values[:, 1:],
            explained_variance_ratio=evr.reshape(N_JOINTS, n_comp - 1),
        )
    except ValueError as exc:
        raise DataError(f"{path}: {exc}") from exc


def scores_table(scores: TrialScores) -> pa.Table:
    """One row per (trial, joint): ``q_bar`` and the weights, in key then joint order."""
    n, s_max = len(scores.keys), scores.alpha.shape[2]
    cols: dict[str, np.ndarray] = {
        **key_columns(scores.keys, tile=N_JOINTS),
        "joint": np.repeat(np.arange(1, N_JOINTS + 1), n).astype(np.int8),
        "q_bar": scores.q_bar.T.ravel(),  # joint-major, as the key columns
    }
    for i in range(s_max):
        cols[f"alpha_{i + 1}"] = scores.alpha[:, :, i].T.ravel()
    table = pa.table(cols, schema=scores_schema(s_max))
    return table.sort_by([(c, "ascending") for c in (*TRIAL_KEYS, "joint")])


def write_scores(scores: TrialScores, folder: Path) -> Path:
    """Write ``scores.parquet`` into ``folder`` (atomically) with its manifest; returns its path."""
    path = folder / SCORES_FILE
    _write(scores_table(scores), path, "scores")
    return path


def read_scores(folder: Path) -> TrialScores:
    """Read the ``scores.parquet`` of :func:`write_scores` (trials in key order)."""
    path = folder / SCORES_FILE
    table, manifest = _read(path, "scores", [*TRIAL_KEYS, "joint", "q_bar"])
    check_rows(path, manifest, table)
    s_max = sum(1 for c in table.column_names if c.startswith("alpha_"))
    if table.num_rows % N_JOINTS:
        raise DataError(f"{path}: {table.num_rows} rows is not 7 joints per trial")
    table = table.sort_by([(c, "ascending") for c in (*TRIAL_KEYS, "joint")])
    n = table.num_rows // N_JOINTS
    joints = table.column("joint").to_numpy().reshape(n, N_JOINTS)
    if np.any(joints != np.arange(1, N_JOINTS + 1)):
        raise DataError(f"{path}: every trial needs one row per joint 1..7")
    alpha = np.stack([table.column(f"alpha_{i}").to_numpy() for i in range(1, s_max + 1)], axis=-1)
    return TrialScores(
        keys=keys_of_table(table)[::N_JOINTS],
        q_bar=table.column("q_bar").to_numpy().reshape(n, N_JOINTS),
        alpha=alpha.reshape(n, N_JOINTS, s_max),
    )
