"""The ``*_rejected.parquet`` tables of the calibrate and identify stages: what was left out and why."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

from pipeline.core.io import write_table

#: One row per rejected subject or trial; ``task``/``rep`` are null for a whole subject.
REJECTED = pa.schema(
    [
        pa.field("key", pa.string(), nullable=False),  # e.g. "s03" or "s03/t12/r2"
        pa.field("subject", pa.int16(), nullable=False),
        pa.field("task", pa.int8()),
        pa.field("rep", pa.int8()),
        pa.field("stage", pa.string(), nullable=False),
        pa.field("reason", pa.string(), nullable=False),
    ]
)


def key_string(subject: int, task: int | None = None, rep: int | None = None) -> str:
    return f"s{subject:02d}" if task is None else f"s{subject:02d}/t{task:02d}/r{rep}"


@dataclass
class Rejected:
    """Rejections collected by a stage, logged as they come and written at the end."""

    stage: str
    rows: list[dict] = field(default_factory=list)

    def add(self, subject: int, reason: str, task: int | None = None, rep: int | None = None,
            logger: logging.Logger | None = None) -> None:
        key = key_string(subject, task, rep)
        self.rows.append({"key": key, "subject": subject, "task": task, "rep": rep, "stage": self.stage, "reason": reason})
        if logger is not None:
            logger.warning("%s: rejected %s: %s", self.stage, key, reason)

    def __len__(self) -> int:
        return len(self.rows)

    def table(self) -> pa.Table:
        return pa.Table.from_pylist(self.rows, schema=REJECTED)

    def write(self, path: Path) -> Path:
        """Always written (possibly empty), so no stale rejections survive a rerun."""
        return write_table(self.table(), path)
