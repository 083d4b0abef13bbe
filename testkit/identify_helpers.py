"""Run calibrate / identify on the tiny synthetic dataset, or on a damaged copy of it (test helper)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.core.artifacts.raw import MARKERS_FILE


def overrides_with(base: list[str], **paths: Path) -> list[str]:
    """``base`` overrides with some ``paths.*`` replaced (e.g. processed=..., raw=...)."""
    out = [o for o in base if not any(o.startswith(f"paths.{k}=") for k in paths)]
    return out + [f"paths.{k}={v}" for k, v in paths.items()]


def copy_raw(raw_dir: Path, root: Path, name: str = "tiny") -> Path:
    """Copy a raw dataset's keyed folder to ``root/raw/<name>/<key>`` (to damage it): runs with the same
    settings and ``paths.raw=root/raw`` read the copy (the key does not depend on where the dataset is)."""
    dest = root / "raw" / name / raw_dir.name
    shutil.copytree(raw_dir, dest)
    return dest


def copy_calibration(ctx, dest: Path) -> None:
    """Copy a run's calibrate output (its keyed folder) into another processed folder ``dest``."""
    folder = ctx.stage_dir("calibrate")
    shutil.copytree(folder, dest / "calibrate" / folder.name)


def damage(raw_dir: Path, edits: list[tuple[tuple[int, int, int], list[str], slice, np.ndarray | None]]) -> None:
    """Rewrite ``markers.parquet`` with some samples removed (NaN) or moved.

    Parameters
    ----------
    edits : list of (key, markers, frames, offset)
        For trial ``key`` and markers named in ``markers`` over ``frames``:
        set the samples to NaN (``offset`` None) or add ``offset`` (mm, shape (3,)).
    """
    path = raw_dir / MARKERS_FILE
    table = pq.read_table(path)
    schema = table.schema
    xyz = np.stack([table[c].to_numpy(zero_copy_only=False).copy() for c in ("x_mm", "y_mm", "z_mm")], axis=1)
    subject = table["subject"].to_numpy()
    task = table["task"].to_numpy()
    rep = table["rep"].to_numpy()
    frame = table["frame"].to_numpy()
    marker = np.asarray(pc.cast(table["marker"], pa.string()).to_numpy(zero_copy_only=False))
    for (s, t, r), names, frames, offset in edits:
        n = int(frame[(subject == s) & (task == t) & (rep == r)].max()) + 1
        wanted = np.zeros(n, dtype=bool)
        wanted[frames] = True
        rows = (subject == s) & (task == t) & (rep == r) & np.isin(marker, names)
        rows &= wanted[np.minimum(frame, n - 1)]
        if offset is None:
            xyz[rows] = np.nan
        else:
            xyz[rows] += offset
    columns = {name: table[name] for name in schema.names}
    for i, c in enumerate(("x_mm", "y_mm", "z_mm")):
        columns[c] = pa.array(xyz[:, i], type=schema.field(c).type)
    pq.write_table(pa.table(columns, schema=schema), path)


def swap_labels(raw_dir: Path, key: tuple[int, int, int], pairs: list[tuple[str, str]]) -> None:
    """Rewrite ``markers.parquet`` with the samples of each pair of labels exchanged in trial ``key`` (a label swap)."""
    path = raw_dir / MARKERS_FILE
    table = pq.read_table(path)
    xyz = np.stack([table[c].to_numpy(zero_copy_only=False).copy() for c in ("x_mm", "y_mm", "z_mm")], axis=1)
    s, t, r = (table[c].to_numpy() for c in ("subject", "task", "rep"))
    frame = table["frame"].to_numpy()
    marker = np.asarray(pc.cast(table["marker"], pa.string()).to_numpy(zero_copy_only=False))
    trial = (s == key[0]) & (t == key[1]) & (r == key[2])
    swapped = xyz.copy()
    for a, b in pairs:
        rows_a, rows_b = np.flatnonzero(trial & (marker == a)), np.flatnonzero(trial & (marker == b))
        rows_a, rows_b = rows_a[np.argsort(frame[rows_a])], rows_b[np.argsort(frame[rows_b])]
        swapped[rows_a], swapped[rows_b] = xyz[rows_b], xyz[rows_a]
    columns = {name: table[name] for name in table.schema.names}
    for i, c in enumerate(("x_mm", "y_mm", "z_mm")):
        columns[c] = pa.array(swapped[:, i], type=table.schema.field(c).type)
    pq.write_table(pa.table(columns, schema=table.schema), path)
