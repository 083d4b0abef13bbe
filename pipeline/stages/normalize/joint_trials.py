"""Per-trial joint trajectories from the identify stage's ``joints/`` tables.

Turns the long table (one row per trial and frame) into one array per trial,
checks each trial and says why one is unusable, so the normalize stage
records a rejection instead of carrying NaN into the basis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline.core.types import FloatArray
from pipeline.core.schemas import JOINT_COLUMNS, TRIAL_FIELDS, TRIAL_KEYS

TrialKey = tuple[int, int, int]

#: Boolean columns whose *True* means the sample is good; any other boolean
#: column of the joints table is read as "flagged bad when True".
GOOD_FLAG_PREFIXES = ("ok", "valid", "converged")

REJECTION_SCHEMA = pa.schema(
    TRIAL_FIELDS
    + [
        pa.field("reason", pa.string(), nullable=False),
        pa.field("detail", pa.string(), nullable=False),
    ]
)


@dataclass
class Rejections:
    """Trials left out, each with a reason code and a human-readable detail."""

    rows: list[tuple[TrialKey, str, str]] = field(default_factory=list)

    def add(self, key: TrialKey, reason: str, detail: str) -> None:
        self.rows.append((key, reason, detail))

    def __len__(self) -> int:
        return len(self.rows)

    def keys(self) -> set[TrialKey]:
        return {k for k, _, _ in self.rows}

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for _, reason, _ in self.rows:
            out[reason] = out.get(reason, 0) + 1
        return out

    def to_table(self) -> pa.Table:
        rows = sorted(self.rows)
        return pa.table(
            {
                "subject": np.array([k[0] for k, _, _ in rows], dtype=np.int16),
                "task": np.array([k[1] for k, _, _ in rows], dtype=np.int8),
                "rep": np.array([k[2] for k, _, _ in rows], dtype=np.int8),
                "reason": [r for _, r, _ in rows],
                "detail": [d for _, _, d in rows],
            },
            schema=REJECTION_SCHEMA,
        )


@dataclass(frozen=True)
class JointTrial:
    """One trial on a uniform time grid starting at 0.

    Attributes
    ----------
    key : (subject, task, rep)
    q_rad : array, shape (n_frames, 7)
    dt_s : float
        Sample period (s).
    """

    key: TrialKey
    q_rad: FloatArray
    dt_s: float

    @property
    def duration_s(self) -> float:
        return (self.q_rad.shape[0] - 1) * self.dt_s


def split_trials(table: pa.Table) -> list[tuple[TrialKey, FloatArray, FloatArray]]:
    """Split a joints table into ``(key, time_s (n,), q (n, 7))`` per trial.

    Boolean flag columns mark samples as bad (set to NaN, see
    :data:`GOOD_FLAG_PREFIXES`), so they go through the same NaN policy.
    """
    def key_columns(tab: pa.Table) -> np.ndarray:
        return np.stack([tab.column(k).to_numpy().astype(np.int64) for k in (*TRIAL_KEYS, "frame")])  # (4, n)

    keys = key_columns(table)
    # Sort only if needed (the identify stage writes trials in order already):
    # rows are ordered if each step increases the first key that changes.
    if keys.shape[1] > 1:
        step = np.diff(keys, axis=1)
        nz = step != 0
        first = np.argmax(nz, axis=0)
        if not np.all(nz.any(axis=0) & (step[first, np.arange(step.shape[1])] > 0)):
            table = table.sort_by([(k, "ascending") for k in (*TRIAL_KEYS, "frame")])
            keys = key_columns(table)
    keys = keys[:3]
    time_s = table.column("time_s").to_numpy().astype(float)
    # Joint-major (7, n): stacking columns is a cheap concatenation; each
    # trial is handed out as a (n_frames, 7) view.
    q = np.stack([table.column(c).to_numpy(zero_copy_only=False).astype(float) for c in JOINT_COLUMNS])
    for name in table.column_names:
        if name in (*TRIAL_KEYS, "frame", "time_s", *JOINT_COLUMNS):
            continue
        if pa.types.is_boolean(table.schema.field(name).type):
            flag = table.column(name).fill_null(False).to_numpy(zero_copy_only=False).astype(bool)
            bad = ~flag if name.lower().startswith(GOOD_FLAG_PREFIXES) else flag
            q[:, bad] = np.nan
    if keys.shape[1] == 0:
        return []
    change = np.flatnonzero(np.any(np.diff(keys, axis=1) != 0, axis=0)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [keys.shape[1]]])
    return [(tuple(int(v) for v in keys[:, a]), time_s[a:b], q[:, a:b].T) for a, b in zip(starts, ends)]


def _nan_runs(bad: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in a boolean vector."""
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def clean_trial(
    key: TrialKey,
    time_s: FloatArray,
    q: FloatArray,
    *,
    min_frames: int,
    max_gap_frames: int,
    flat_tol_rad: float,
    rejections: Rejections,
) -> JointTrial | None:
    """Check one trial and bring it to a uniform grid; None if rejected.

    * NaN runs (a sample is bad if any joint is NaN) of at most
      ``max_gap_frames`` are interpolated linearly inside the trial and
      trimmed at its ends; a longer run rejects the trial (``nan_samples``).
    * Fewer than ``min_frames`` frames: ``too_short``.
    * Every joint's range below ``flat_tol_rad``: ``flat`` (nothing to align).
    * Non-uniform sampling is resampled linearly at the median period.
    """
    label = f"trial s{key[0]:02d} t{key[1]:02d} r{key[2]}"
    ok_time = np.isfinite(time_s)
    bad = ~np.all(np.isfinite(q), axis=1) | ~ok_time
    if bad.any():
        runs = _nan_runs(bad)
        longest = max(b - a for a, b in runs)
        if longest > max_gap_frames:
            rejections.add(key, "nan_samples", f"{label}: {int(bad.sum())} NaN/flagged samples, a run of {longest} frames > normalize.max_gap_frames={max_gap_frames}")
            return None
        keep = np.ones(bad.size, dtype=bool)
        for a, b in runs:
            if a == 0 or b == bad.size:
                keep[a:b] = False  # trim the ends
        time_s, q, bad = time_s[keep], q[keep], bad[keep]
        if bad.any() and (~bad).sum() >= 2:
            good = ~bad
            for j in range(q.shape[1]):
                q[bad, j] = np.interp(time_s[bad], time_s[good], q[good, j])
    n = q.shape[0]
    if n < min_frames:
        rejections.add(key, "too_short", f"{label}: {n} usable frames < normalize.min_frames={min_frames}")
        return None
    dt = np.diff(time_s)
    dt_med = float(np.median(dt))
    if not dt_med > 0:
        rejections.add(key, "bad_time", f"{label}: time_s is not increasing")
        return None
    if np.any(dt <= 0) or np.max(np.abs(dt - dt_med)) > 1e-6 * dt_med:
        if np.any(dt <= 0):
            rejections.add(key, "bad_time", f"{label}: time_s is not strictly increasing")
            return None
        grid = time_s[0] + np.arange(int(np.floor((time_s[-1] - time_s[0]) / dt_med)) + 1) * dt_med
        q = np.stack([np.interp(grid, time_s, q[:, j]) for j in range(q.shape[1])], axis=1)
    span = np.ptp(q, axis=0)
    if np.all(span < flat_tol_rad):
        rejections.add(key, "flat", f"{label}: every joint moves less than normalize.flat_tol_rad={flat_tol_rad} rad")
        return None
    return JointTrial(key=key, q_rad=np.ascontiguousarray(q), dt_s=dt_med)


def is_flat(q: FloatArray, flat_tol_rad: float) -> bool:
    """True if no joint of ``q`` (n, 7) spans ``flat_tol_rad`` or more."""
    return bool(np.all(np.ptp(q, axis=0) < flat_tol_rad))


def table_subjects_tasks(table: pa.Table) -> tuple[list[int], list[int]]:
    """Distinct subject and task ids of a table with trial keys."""
    subjects = sorted(int(s) for s in pc.unique(table.column("subject")).to_pylist())
    tasks = sorted(int(t) for t in pc.unique(table.column("task")).to_pylist())
    return subjects, tasks
