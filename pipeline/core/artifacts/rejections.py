"""The ``<stage>_rejected.parquet`` tables: what a stage left out and why (one schema for all stages).

A subject or trial that a stage drops is always a row here, never silently
missing: ``key`` (``s03`` or ``s03/t12/r2``), ``subject``, ``task`` and ``rep``
(null for a whole subject), ``stage``, ``reason`` (a sentence, or a short code
where the stage has a fixed set of reasons, e.g. normalize's ``too_short``) and
``detail`` (more about that case, or null).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from pipeline.core.io.files import write_table
from pipeline.core.vocabulary.trials import TrialKey, key_label

#: One row per rejected subject or trial.
REJECTED = pa.schema(
    [
        pa.field("key", pa.string(), nullable=False),
        pa.field("subject", pa.int16(), nullable=False),
        pa.field("task", pa.int8()),
        pa.field("rep", pa.int8()),
        pa.field("stage", pa.string(), nullable=False),
        pa.field("reason", pa.string(), nullable=False),
        pa.field("detail", pa.string()),
    ]
)


def rejected_file(stage: str) -> str:
    """File name of a stage's rejection table."""
    return f"{stage}_rejected.parquet"


@dataclass
class Rejections:
    """Rejections collected by a stage, logged as they come and written at the end."""

    stage: str
    rows: list[dict[str, Any]] = field(default_factory=list)

    def add(self, what: int | TrialKey, reason: str, detail: str | None = None,
            logger: logging.Logger | None = None) -> None:
        """Record a rejected subject (``what`` an id) or trial (``what`` a :class:`TrialKey`)."""
        if isinstance(what, tuple):
            subject, task, rep = (int(v) for v in what)
        else:
            subject, task, rep = int(what), None, None
        key = key_label(subject, task, rep)
        self.rows.append({"key": key, "subject": subject, "task": task, "rep": rep, "stage": self.stage,
                          "reason": reason, "detail": detail})
        if logger is not None:
            logger.warning("%s: rejected %s: %s%s", self.stage, key, reason, f" ({detail})" if detail else "")

    def __len__(self) -> int:
        return len(self.rows)

    def counts(self) -> dict[str, int]:
        """Rejections per reason."""
        return dict(Counter(r["reason"] for r in self.rows))

    def table(self) -> pa.Table:
        """Rows sorted by subject, task and rep (a whole subject first)."""
        rows = sorted(self.rows, key=lambda r: (r["subject"], r["task"] or 0, r["rep"] or 0))
        return pa.Table.from_pylist(rows, schema=REJECTED)

    def write(self, folder: Path) -> Path:
        """Write ``<folder>/<stage>_rejected.parquet``.

        Always written (possibly empty), so no stale rejections survive a rerun.
        """
        return write_table(self.table(), folder / rejected_file(self.stage))
