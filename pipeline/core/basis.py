"""The functional basis (eq. 5): what the fPCA stage writes and the planner reads.

On disk, in ``data/processed/<dataset>/fpca/<selection tag>/``:

* ``basis.parquet``: ``joint`` (1-7), ``component`` (0 for ``S_0``, then
  ``1..s_max``), ``sample``, ``t_norm`` (normalised time in [0, 1]), ``value``
  (rad; components have unit L2 norm on [0, 1]);
* ``variance.parquet``: ``joint``, ``component`` (1..s_max),
  ``explained_variance_ratio``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.core.arm import N_JOINTS
from pipeline.core.types import FloatArray
from pipeline.core.errors import DataError
from pipeline.core.io import read_table, write_table

BASIS_FILE = "basis.parquet"
VARIANCE_FILE = "variance.parquet"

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


@dataclass(frozen=True)
class FunctionalBasis:
    """Per-joint mean trajectory and functional principal components on a grid.

    Attributes
    ----------
    t_norm : array, shape (n_samples,)
        Normalised time grid on [0, 1].
    mean_rad : array, shape (7, n_samples)
        ``S_0``: the mean of the centred trajectories, per joint.
    components : array, shape (7, s_max, n_samples)
        ``S_1..S_smax`` per joint, unit L2 norm on [0, 1], mutually orthogonal.
    explained_variance_ratio : array, shape (7, s_max)
    """

    t_norm: FloatArray
    mean_rad: FloatArray
    components: FloatArray
    explained_variance_ratio: FloatArray

    def __post_init__(self) -> None:
        n = self.t_norm.shape[0]
        if self.mean_rad.shape != (N_JOINTS, n):
            raise ValueError(f"mean_rad must have shape (7, {n}), got {self.mean_rad.shape}")
        if self.components.ndim != 3 or self.components.shape[0] != N_JOINTS or self.components.shape[2] != n:
            raise ValueError(f"components must have shape (7, s_max, {n}), got {self.components.shape}")
        if self.explained_variance_ratio.shape != self.components.shape[:2]:
            raise ValueError("explained_variance_ratio must have shape (7, s_max)")
        for name in ("t_norm", "mean_rad", "components", "explained_variance_ratio"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"basis {name} has non-finite values")

    @property
    def n_components(self) -> int:
        return self.components.shape[1]


def write_basis(basis: FunctionalBasis, folder: Path) -> None:
    """Write ``basis.parquet`` and ``variance.parquet`` into ``folder`` (atomically)."""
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
    write_table(table, folder / BASIS_FILE)
    write_table(variance, folder / VARIANCE_FILE)


def read_basis(folder: Path) -> FunctionalBasis:
    """Read a basis written by :func:`write_basis`; names the fpca stage if absent."""
    path = folder / BASIS_FILE
    table = read_table(path, producer="fpca", required=BASIS_SCHEMA.names)
    var = read_table(folder / VARIANCE_FILE, producer="fpca", required=VARIANCE_SCHEMA.names)
    df = table.to_pandas().sort_values(["joint", "component", "sample"])
    joints = sorted(df["joint"].unique())
    if joints != list(range(1, N_JOINTS + 1)):
        raise DataError(f"{path}: joints {joints}, expected 1..7")
    n = df["sample"].nunique()
    n_comp = df["component"].nunique()
    if len(df) != N_JOINTS * n_comp * n:
        raise DataError(f"{path}: {len(df)} rows is not 7 joints x {n_comp} components x {n} samples")
    values = df["value"].to_numpy().reshape(N_JOINTS, n_comp, n)
    t_norm = df["t_norm"].to_numpy()[:n]
    vdf = var.to_pandas().sort_values(["joint", "component"])
    evr = vdf["explained_variance_ratio"].to_numpy()
    if evr.size != N_JOINTS * (n_comp - 1):
        raise DataError(f"{folder / VARIANCE_FILE}: expected {N_JOINTS * (n_comp - 1)} rows, got {evr.size}")
    try:
        return FunctionalBasis(
            t_norm=t_norm,
            mean_rad=values[:, 0],
            components=values[:, 1:],
            explained_variance_ratio=evr.reshape(N_JOINTS, n_comp - 1),
        )
    except ValueError as exc:
        raise DataError(f"{path}: {exc}") from exc
