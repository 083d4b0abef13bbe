"""Parquet and JSON I/O: atomic writes, schema checks and clear read errors.

Every file is written under a temporary name in the destination folder and
renamed into place once complete, so an interrupted run never leaves a
half-written file where a later stage would read it.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.errors import DataError, MissingInputError

#: Options of every Parquet file the pipeline writes (deterministic output bytes).
PARQUET_OPTIONS: dict[str, Any] = {"compression": "zstd", "write_statistics": True}


def _temporary_sibling(path: Path) -> Path:
    return path.with_name(f".tmp-{uuid.uuid4().hex[:8]}-{path.name}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place on success.

    Works for files and folders. On an exception the temporary is removed and
    whatever stood at ``path`` before is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_sibling(path)
    try:
        yield tmp
        if path.is_dir() and tmp.is_dir():
            old = _temporary_sibling(path)
            path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()


def write_table(table: pa.Table, path: str | Path, *, row_group_size: int | None = None) -> Path:
    """Write a table to Parquet atomically; returns the final path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, row_group_size=row_group_size, **PARQUET_OPTIONS)
    return path


def write_tables(tables: Iterable[pa.Table], path: str | Path, schema: pa.Schema) -> Path:
    """Stream tables (e.g. one per subject) into one Parquet file, atomically.

    Each table becomes at least one row group, so readers can filter cheaply.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        with pq.ParquetWriter(tmp, schema, **PARQUET_OPTIONS) as writer:
            for table in tables:
                writer.write_table(table.cast(schema))
    return path


def read_table(
    path: str | Path,
    *,
    columns: Sequence[str] | None = None,
    filters: Any = None,
    producer: str | None = None,
    required: Sequence[str] = (),
) -> pa.Table:
    """Read a Parquet file or folder, failing clearly when it is absent or wrong.

    Parameters
    ----------
    path : path
        File or partitioned folder.
    columns, filters
        Passed to :func:`pyarrow.parquet.read_table`.
    producer : str, optional
        The stage that writes ``path``, named in the error when it is missing.
    required : sequence of str
        Columns that must be present.
    """
    path = Path(path)
    if not path.exists():
        hint = f"; run `python -m pipeline +stage={producer}` first" if producer else ""
        raise MissingInputError(f"missing input {path}{hint}")
    try:
        table = pq.read_table(path, columns=list(columns) if columns else None, filters=filters)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise DataError(f"{path} lacks column(s) {missing}; it has {table.column_names}")
    return table


def write_json(obj: Any, path: str | Path) -> Path:
    """Write JSON atomically (sorted keys, so equal content gives equal bytes)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
    return path


def read_json(path: str | Path) -> Any:
    """Read a JSON file, naming it in any error."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path} is not valid JSON: {exc}") from exc
