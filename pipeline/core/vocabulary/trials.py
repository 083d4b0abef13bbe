"""The trial key ``(subject, task, rep)``: one type, its column schema and its labels.

Every per-trial table starts with the key columns :data:`TRIAL_FIELDS`; every
log line, rejection and Rerun entity names a trial with :func:`key_label`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pyarrow as pa

#: Names of the key columns, in order.
TRIAL_KEYS = ("subject", "task", "rep")

#: The (subject, task, rep) key columns every per-trial table starts with.
TRIAL_FIELDS = [
    pa.field("subject", pa.int16(), nullable=False),
    pa.field("task", pa.int8(), nullable=False),
    pa.field("rep", pa.int8(), nullable=False),
]
_KEY_DTYPES = (np.int16, np.int8, np.int8)


class TrialKey(NamedTuple):
    """One trial: subject id, task id (paper Table 5, or a lab's own: the dataset's task table), repetition (from 1)."""

    subject: int
    task: int
    rep: int

    def __str__(self) -> str:
        return key_label(self.subject, self.task, self.rep)


def key_label(subject: int, task: int | None = None, rep: int | None = None) -> str:
    """``s03`` for a subject, ``s03/t12/r2`` for a trial (logs, rejections, Rerun entities)."""
    return f"s{subject:02d}" if task is None else f"s{subject:02d}/t{task:02d}/r{rep}"


def trial_bounds(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and one-past-last row of each trial in rows sorted by trial.

    Parameters
    ----------
    keys : array of int, shape (n_rows, 3)
        ``subject, task, rep`` per row, rows grouped by trial.

    Returns
    -------
    starts, ends : arrays of int, shape (n_trials,)
        Rows ``starts[i]:ends[i]`` are trial ``i`` (none for no rows).
    """
    keys = np.asarray(keys)
    if keys.shape[0] == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    change = np.flatnonzero(np.any(keys[1:] != keys[:-1], axis=1)) + 1
    return np.concatenate([[0], change]), np.concatenate([change, [keys.shape[0]]])


def as_key(key: Sequence[int]) -> TrialKey:
    """A :class:`TrialKey` of plain ints from any (subject, task, rep) triple."""
    subject, task, rep = key
    return TrialKey(int(subject), int(task), int(rep))


def key_columns(keys: Sequence[Sequence[int]], *, repeat: int | np.ndarray = 1, tile: int = 1) -> dict[str, np.ndarray]:
    """The typed key columns of a table with ``repeat`` rows per key, the whole block ``tile`` times.

    Parameters
    ----------
    keys : sequence of (subject, task, rep), length n
    repeat : int or array of int, shape (n,)
        Consecutive rows per key (e.g. the samples of a trial), the same for
        every key or one count per key (e.g. each trial's frames).
    tile : int
        Times the block of ``n * repeat`` rows is repeated (e.g. once per joint).

    Returns
    -------
    dict
        ``subject`` (int16), ``task`` (int8), ``rep`` (int8) arrays of length ``sum(repeat) * tile``.
    """
    k = np.asarray(keys, dtype=np.int64).reshape(len(keys), 3)
    return {
        name: np.tile(np.repeat(k[:, i], repeat), tile).astype(dtype)
        for i, (name, dtype) in enumerate(zip(TRIAL_KEYS, _KEY_DTYPES, strict=True))
    }


def keys_of_table(table: pa.Table) -> list[TrialKey]:
    """The key of every row of a table with the key columns."""
    cols = [table.column(c).to_numpy() for c in TRIAL_KEYS]
    return [TrialKey(int(s), int(t), int(r)) for s, t, r in zip(*cols, strict=True)]
