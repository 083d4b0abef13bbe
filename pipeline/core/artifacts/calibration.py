"""The calibration (eq. 1-2): what the calibrate stage writes and identify reads.

On disk, ``data/processed/<dataset>/calibration.parquet``, one row per
calibrated subject: ``subject``, the 14 parameters
``p_G`` (:data:`pipeline.core.markers.models.PARAM_NAMES`, units in the names),
``residual_rms_mm`` (inlier RMS marker distance of the fit), ``n_frames_used``
(N_p actually used), ``n_residuals`` (marker samples), ``n_outliers`` (samples
beyond ``calibrate.outlier_mm``, left out of the RMS), ``nfev``, ``at_bounds``
(parameters that ended on a D_p bound, within 0.1 % of its width; comma-separated) and ``status`` (the
optimiser's message); its manifest beside it.

Beside it, the calibration's diagnoses (each with its manifest; read by
people and reports, not by the next stage):

* ``calibration_residuals.parquet``: the fit's residual per trial and
  marker over the calibration frames, calibrated and rejected subjects alike:
  ``subject``, ``task``, ``rep``, ``marker``, ``n_samples`` (calibration
  frames of that trial showing the marker), ``n_outliers`` (of them, beyond
  ``calibrate.outlier_mm``), ``residual_rms_mm`` (RMS distance between
  measured and predicted marker, outliers included) and ``calibrated``
  (the subject's fit was accepted);
* ``calibration_swaps.parquet``: clusters whose mutual marker distances
  disagree with the static layout in a trial (suspect label swaps,
  :mod:`pipeline.core.markers.swaps`): ``subject``, ``task``, ``rep``,
  ``cluster`` (segment), ``markers`` (its labels, comma-separated),
  ``permutation`` (the relabelling that fits, e.g. ``RUAR1<->RUAR3``; null if
  none fits within ``calibrate.swap_tolerance_mm``), ``n_frames`` (frames that
  disagree), ``n_frames_total``, ``before_mm`` and ``after_mm`` (distance
  misfit RMS over those frames as recorded and relabelled).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.core.artifacts.manifest import check_rows, describe, read_manifest, write_manifest
from pipeline.core.io.files import read_table, write_table
from pipeline.core.markers.models import PARAM_NAMES
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.types import FloatArray

ARTIFACT = "calibration"
FORMAT_VERSION = 1
PRODUCER = "calibrate"
CALIBRATION_FILE = "calibration.parquet"
RESIDUALS_FILE = "calibration_residuals.parquet"
SWAPS_FILE = "calibration_swaps.parquet"

#: Schema of ``calibration.parquet``.
SCHEMA = pa.schema(
    [pa.field("subject", pa.int16(), nullable=False)]
    + [pa.field(p, pa.float64(), nullable=False) for p in PARAM_NAMES]
    + [
        pa.field("residual_rms_mm", pa.float64(), nullable=False),
        pa.field("n_frames_used", pa.int32(), nullable=False),
        pa.field("n_residuals", pa.int32(), nullable=False),
        pa.field("n_outliers", pa.int32(), nullable=False),
        pa.field("nfev", pa.int32(), nullable=False),
        pa.field("at_bounds", pa.string(), nullable=False),
        pa.field("status", pa.string(), nullable=False),
    ]
)

#: Schema of ``calibration_residuals.parquet``: one row per subject, trial and marker seen in a calibration frame.
RESIDUALS_SCHEMA = pa.schema(
    [
        pa.field("subject", pa.int16(), nullable=False),
        pa.field("task", pa.int8(), nullable=False),
        pa.field("rep", pa.int8(), nullable=False),
        pa.field("marker", pa.string(), nullable=False),
        pa.field("n_samples", pa.int32(), nullable=False),
        pa.field("n_outliers", pa.int32(), nullable=False),
        pa.field("residual_rms_mm", pa.float64(), nullable=False),
        pa.field("calibrated", pa.bool_(), nullable=False),
    ]
)

#: Schema of ``calibration_swaps.parquet``: one row per trial and cluster whose distances disagree with its layout.
SWAPS_SCHEMA = pa.schema(
    [
        pa.field("subject", pa.int16(), nullable=False),
        pa.field("task", pa.int8(), nullable=False),
        pa.field("rep", pa.int8(), nullable=False),
        pa.field("cluster", pa.string(), nullable=False),
        pa.field("markers", pa.string(), nullable=False),
        pa.field("permutation", pa.string()),
        pa.field("n_frames", pa.int32(), nullable=False),
        pa.field("n_frames_total", pa.int32(), nullable=False),
        pa.field("before_mm", pa.float64(), nullable=False),
        pa.field("after_mm", pa.float64(), nullable=False),
    ]
)


def _record(row: Any) -> dict[str, Any]:
    """A calibrated subject as a table row.

    ``row`` has the attributes ``subject``, ``params`` (shape (14,)), ``at_bounds``
    (names) and the other columns of :data:`SCHEMA`.
    """
    params = np.asarray(row.params, dtype=float).tolist()
    return {
        "subject": int(row.subject), **dict(zip(PARAM_NAMES, params, strict=True)),
        **{name: getattr(row, name) for name in SCHEMA.names[1 + len(PARAM_NAMES):] if name != "at_bounds"},
        "at_bounds": ",".join(row.at_bounds),
    }


def calibration_path(processed_dir: Path) -> Path:
    """``<processed>/calibration.parquet``."""
    return processed_dir / CALIBRATION_FILE


def write_calibration(rows: Sequence[Any], processed_dir: Path) -> pa.Table:
    """Write the table and its manifest (atomically); returns the table.

    ``rows`` are records with ``subject``, ``params`` (shape (14,), PARAM_NAMES
    order), ``at_bounds`` (names) and the remaining columns of :data:`SCHEMA`
    as attributes (:class:`pipeline.stages.calibrate.subject.CalibrationRow`).
    """
    table = pa.Table.from_pylist([_record(r) for r in rows], schema=SCHEMA)
    path = calibration_path(processed_dir)
    write_table(table, path)
    write_manifest(path, describe(ARTIFACT, FORMAT_VERSION, PRODUCER, table))
    return table


def read_calibration(processed_dir: Path) -> dict[int, FloatArray]:
    """Calibrated ``p_G`` per subject, shape (14,) each; checked against the manifest.

    Raises
    ------
    MissingInputError
        If the table is absent (names the calibrate stage).
    DataError
        If it is incomplete, of another format version, or holds non-finite parameters.
    """
    path = calibration_path(processed_dir)
    table = read_table(path, producer=PRODUCER, required=["subject", *PARAM_NAMES])
    check_rows(path, read_manifest(path, ARTIFACT, FORMAT_VERSION, PRODUCER), table)
    params = np.stack([table[p].to_numpy() for p in PARAM_NAMES], axis=1)
    if not np.all(np.isfinite(params)):
        raise DataError(f"{path}: non-finite calibrated parameters")
    return {int(s): params[i] for i, s in enumerate(table["subject"].to_numpy())}


def _write_rows(rows: Sequence[dict[str, Any]], schema: pa.Schema, path: Path) -> pa.Table:
    """Rows (dicts of ``schema``'s columns), sorted by trial, as ``path`` with its manifest."""
    rows = sorted(rows, key=lambda r: (r["subject"], r["task"], r["rep"]))
    table = pa.Table.from_pylist(list(rows), schema=schema)
    write_table(table, path)
    write_manifest(path, describe(path.name.removesuffix(".parquet"), FORMAT_VERSION, PRODUCER, table))
    return table


def write_diagnoses(residuals: Sequence[dict[str, Any]], swaps: Sequence[dict[str, Any]],
                    processed_dir: Path) -> tuple[pa.Table, pa.Table]:
    """Write ``calibration_residuals.parquet`` and ``calibration_swaps.parquet`` (with manifests; possibly empty).

    ``residuals`` and ``swaps`` are dicts with the columns of :data:`RESIDUALS_SCHEMA` and
    :data:`SWAPS_SCHEMA` (:mod:`pipeline.stages.calibrate.diagnosis`).
    """
    return (_write_rows(residuals, RESIDUALS_SCHEMA, processed_dir / RESIDUALS_FILE),
            _write_rows(swaps, SWAPS_SCHEMA, processed_dir / SWAPS_FILE))


def read_diagnoses(processed_dir: Path) -> tuple[pa.Table, pa.Table]:
    """The residual and swap tables of a calibration, checked against their manifests.

    Raises
    ------
    MissingInputError
        If a table is absent (a calibration written before the diagnoses existed: rerun calibrate).
    DataError
        If a table is incomplete or of another format version.
    """
    out = []
    for name, schema in ((RESIDUALS_FILE, RESIDUALS_SCHEMA), (SWAPS_FILE, SWAPS_SCHEMA)):
        path = processed_dir / name
        table = read_table(path, producer=PRODUCER, required=schema.names)
        check_rows(path, read_manifest(path, name.removesuffix(".parquet"), FORMAT_VERSION, PRODUCER), table)
        out.append(table)
    return out[0], out[1]
