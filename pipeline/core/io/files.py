"""Parquet and JSON I/O: atomic writes, schema checks and clear read errors.

Every file is written under a temporary name in the destination folder and
renamed into place once complete, so an interrupted run never leaves a
half-written file where a later stage would read it; a full disk
(ENOSPC, from Python, Arrow or the Rerun writer) is a
:class:`~pipeline.core.vocabulary.errors.DiskFullError` naming the file, its
temporary removed (:func:`atomic_path`). Temporary names carry
their host and process id (:func:`temporary_name`), so the temporaries of a
run that was killed can be told from a live run's and removed
(:func:`clean_stale_temporaries`).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import uuid
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.vocabulary.errors import DataError, DiskFullError, MissingInputError

#: Options of every Parquet file the pipeline writes (deterministic output bytes).
PARQUET_OPTIONS: dict[str, Any] = {"compression": "zstd", "write_statistics": True}


TMP_PREFIX = ".tmp-"


def temporary_name(name: str) -> str:
    """``.tmp-<host>-<pid>-<random>-<name>``: whose it is, so stale ones can be told from live ones."""
    host = socket.gethostname().replace("-", "_")
    return f"{TMP_PREFIX}{host}-{os.getpid()}-{uuid.uuid4().hex[:8]}-{name}"


def _owner(tmp_name: str) -> tuple[str, int] | None:
    """(host, pid) of a temporary made by :func:`temporary_name`, or None for another name."""
    parts = tmp_name[len(TMP_PREFIX):].split("-", 3)
    if not tmp_name.startswith(TMP_PREFIX) or len(parts) < 4 or not parts[1].isdigit():
        return None
    return parts[0], int(parts[1])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale_temporaries(root: Path) -> list[Path]:
    """The temporaries under ``root`` whose process on this host is gone (never a live run's), sorted."""
    if not root.exists():
        return []
    host = socket.gethostname().replace("-", "_")
    stale = []
    for path in sorted(root.rglob(f"{TMP_PREFIX}*")):
        owner = _owner(path.name)
        if owner is None or owner[0] != host or _alive(owner[1]):
            continue
        stale.append(path)
    return stale


def clean_stale_temporaries(root: Path) -> list[Path]:
    """Remove the temporaries under ``root`` whose process on this host is gone; returns what was removed."""
    removed = []
    for path in stale_temporaries(root):
        if not path.exists():
            continue  # inside a temporary removed before it
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _temporary_sibling(path: Path) -> Path:
    return path.with_name(temporary_name(path.name))


def swap_folder(new: Path, path: Path) -> None:
    """Put the folder ``new`` in place of the folder ``path``, which is renamed aside, then removed.

    At every moment ``path`` is either the old folder whole or the new one
    whole (the gap between the two renames is the only moment it is absent);
    the old one is left under a temporary name if its removal is cut short,
    for :func:`clean_stale_temporaries`.
    """
    old = _temporary_sibling(path)
    path.rename(old)
    new.rename(path)
    shutil.rmtree(old, ignore_errors=True)


#: How libraries that do not raise :class:`OSError` (Arrow, the Rerun writer's Rust code) word ENOSPC.
_ENOSPC_TEXT = (os.strerror(errno.ENOSPC), f"os error {errno.ENOSPC}")


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` (or an exception it was raised from) says the file system is full (ENOSPC)."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno == errno.ENOSPC:
            return True
        if any(text in str(seen) for text in _ENOSPC_TEXT):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def disk_full_error(path: str | Path) -> DiskFullError:
    """The one-line error of a write to ``path`` that found its file system full."""
    return DiskFullError(f"{path}: no space left on device (ENOSPC); nothing was written in its place. Free space "
                         "on that file system (or point paths.raw / paths.processed / hydra.run.dir elsewhere) "
                         "and run again")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place on success.

    Works for files and folders. On an exception the temporary is removed and
    whatever stood at ``path`` before is left untouched; a full file system
    (:func:`is_disk_full`) is reported as a :class:`DiskFullError` naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full_error(path.parent) from None
        raise
    tmp = _temporary_sibling(path)
    try:
        yield tmp
        if path.is_dir() and tmp.is_dir():
            swap_folder(tmp, path)
        else:
            os.replace(tmp, path)
    except Exception as exc:
        if not isinstance(exc, DiskFullError) and is_disk_full(exc):
            raise disk_full_error(path) from None
        raise
    finally:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()


def link_or_copy(source: str | Path, destination: str | Path) -> None:
    """Hard-link ``source`` as ``destination`` (replacing it), or copy it where links are not possible.

    For files that are never changed in place (outputs are replaced whole, by
    rename): a run folder may share them instead of holding copies.
    """
    if os.path.lexists(destination):
        os.unlink(destination)
    try:
        os.link(source, destination)
    except OSError:  # e.g. another file system
        shutil.copy2(source, destination)


def write_table(table: pa.Table, path: str | Path, *, row_group_size: int | None = None) -> Path:
    """Write a table to Parquet atomically; returns the final path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, row_group_size=row_group_size, **PARQUET_OPTIONS)
    return path


class TableSink:
    """Appends tables to one Parquet file being written (see :func:`parquet_sink`)."""

    def __init__(self, writer: pq.ParquetWriter, schema: pa.Schema) -> None:
        self._writer = writer
        self.schema = schema
        self.rows = 0

    def write(self, table: pa.Table) -> None:
        """Append ``table`` (cast to the file's schema) as one or more row groups."""
        self._writer.write_table(table.cast(self.schema))
        self.rows += table.num_rows


@contextmanager
def parquet_sink(path: str | Path, schema: pa.Schema) -> Iterator[TableSink]:
    """Write one Parquet file table by table (e.g. subject by subject), atomically.

    Only the table being written is in memory; the file is renamed into place
    when the block ends without an exception (otherwise it is removed and
    whatever stood at ``path`` stays).
    """
    with atomic_path(path) as tmp, pq.ParquetWriter(tmp, schema, **PARQUET_OPTIONS) as writer:
        yield TableSink(writer, schema)


def write_tables(tables: Iterable[pa.Table], path: str | Path, schema: pa.Schema) -> Path:
    """Stream tables (e.g. one per subject) into one Parquet file, atomically.

    Each table becomes at least one row group, so readers can filter cheaply.
    """
    path = Path(path)
    with parquet_sink(path, schema) as sink:
        for table in tables:
            sink.write(table)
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
