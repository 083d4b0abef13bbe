"""Arrow schemas of the tables the pipeline writes, and a check against them.

Every stage writes its tables with these schemas, so a reader can rely on
column names, types and units (in the names: ``_mm``, ``_rad``, ``_s``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa

from pipeline.core.errors import DataError
from pipeline.core.markers import PARAM_NAMES
from pipeline.core.trials import TRIAL_FIELDS, TRIAL_KEYS  # noqa: F401  (re-exported)

JOINT_COLUMNS = tuple(f"q{i}" for i in range(1, 8))  # joint angles, rad

#: Raw markers, long format: one row per (trial, frame, marker); NaN where occluded.
MARKERS = pa.schema(
    TRIAL_FIELDS
    + [
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("time_s", pa.float64(), nullable=False),
        pa.field("marker", pa.dictionary(pa.int8(), pa.string()), nullable=False),
        # float32: resolution under 0.2 um at 2 m, far below any camera's noise.
        pa.field("x_mm", pa.float32()),
        pa.field("y_mm", pa.float32()),
        pa.field("z_mm", pa.float32()),
    ]
)

#: True (synth) or identified joint angles, one row per (trial, frame).
TRUTH_JOINTS = pa.schema(
    TRIAL_FIELDS
    + [pa.field("frame", pa.int32(), nullable=False), pa.field("time_s", pa.float64(), nullable=False)]
    + [pa.field(q, pa.float64()) for q in JOINT_COLUMNS]
)

#: One row per subject: the 14 model parameters (units in the names).
SUBJECT_PARAMS = pa.schema(
    [pa.field("subject", pa.int16(), nullable=False)] + [pa.field(p, pa.float64()) for p in PARAM_NAMES]
)


def check_columns(table: pa.Table, required: Sequence[str], where: str | Path) -> None:
    """Raise :class:`DataError` naming ``where`` if ``table`` lacks a column."""
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise DataError(f"{where}: missing column(s) {missing}; found {table.column_names}")
