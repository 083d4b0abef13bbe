"""Per-trial joint trajectories from the identify stage's ``joints/`` tables.

Turns the long table (one row per trial and frame) into one array per trial,
checks each trial and says why one is unusable, so the normalize stage
records a rejection instead of carrying NaN into the basis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pyarrow as pa

from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import TRIAL_KEYS, TrialKey, trial_bounds
from pipeline.core.vocabulary.types import FloatArray

#: Boolean columns whose *True* means the sample is good; any other boolean
#: column of the joints table is read as "flagged bad when True".
GOOD_FLAG_PREFIXES = ("ok", "valid", "converged")


class Rejected(NamedTuple):
    """A trial left out: its key, a short reason code (``too_short``, ...) and a sentence about the case."""

    key: TrialKey
    reason: str
    detail: str


@dataclass(frozen=True)
class JointTrial:
    """One trial on a uniform time grid starting at 0.

    Attributes
    ----------
    key : TrialKey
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
    def sort_columns(tab: pa.Table) -> np.ndarray:
        return np.stack([tab.column(k).to_numpy().astype(np.int64) for k in (*TRIAL_KEYS, "frame")])  # (4, n)

    keys = sort_columns(table)
    # Sort only if needed (the identify stage writes trials in order already):
    # rows are ordered if each step increases the first key that changes.
    if keys.shape[1] > 1:
        step = np.diff(keys, axis=1)
        nz = step != 0
        first = np.argmax(nz, axis=0)
        if not np.all(nz.any(axis=0) & (step[first, np.arange(step.shape[1])] > 0)):
            table = table.sort_by([(k, "ascending") for k in (*TRIAL_KEYS, "frame")])
            keys = sort_columns(table)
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
    starts, ends = trial_bounds(keys.T)
    return [(TrialKey(*(int(v) for v in keys[:, a])), time_s[a:b], q[:, a:b].T)
            for a, b in zip(starts, ends, strict=True)]


def trial_label(key: TrialKey) -> str:
    """``trial s02 t12 r1``: how a rejection's detail names its trial."""
    return f"trial s{key[0]:02d} t{key[1]:02d} r{key[2]}"


def _nan_runs(bad: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in a boolean vector."""
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def clean_trial(
    key: TrialKey,
    time_s: FloatArray,
    q: FloatArray,
    *,
    min_frames: int,
    max_gap_frames: int,
    flat_tol_rad: float,
) -> JointTrial | Rejected:
    """Check one trial and bring it to a uniform grid, or say why it is unusable.

    * NaN runs (a sample is bad if any joint is NaN) at the trial's ends are
      trimmed first, whatever their length (the recording started early or
      stopped late); inside the trial, runs of at most ``max_gap_frames`` are
      interpolated linearly and a longer run rejects the trial (``nan_samples``).
    * Fewer than ``min_frames`` frames (after trimming): ``too_short``.
    * Every joint's range below ``flat_tol_rad``: ``flat`` (nothing to align).
    * Non-uniform sampling is resampled linearly at the median period.
    """
    label = trial_label(key)
    ok_time = np.isfinite(time_s)
    bad = ~np.all(np.isfinite(q), axis=1) | ~ok_time
    if bad.any():
        runs = _nan_runs(bad)
        keep = np.ones(bad.size, dtype=bool)
        for a, b in runs:
            if a == 0 or b == bad.size:
                keep[a:b] = False  # trim the ends
        longest = max((b - a for a, b in runs if a > 0 and b < bad.size), default=0)
        if longest > max_gap_frames:
            return Rejected(key, "nan_samples", f"{label}: {int(bad[keep].sum())} NaN/flagged samples inside the "
                                                f"trial, a run of {longest} frames > "
                                                f"normalize.max_gap_frames={max_gap_frames}")
        time_s, q, bad = time_s[keep], q[keep], bad[keep]
        if bad.any() and (~bad).sum() >= 2:
            good = ~bad
            for j in range(q.shape[1]):
                q[bad, j] = np.interp(time_s[bad], time_s[good], q[good, j])
    n = q.shape[0]
    if n < min_frames:
        return Rejected(key, "too_short", f"{label}: {n} usable frames < normalize.min_frames={min_frames}")
    dt = np.diff(time_s)
    dt_med = float(np.median(dt))
    if not dt_med > 0:
        return Rejected(key, "bad_time", f"{label}: time_s is not increasing")
    if np.any(dt <= 0) or np.max(np.abs(dt - dt_med)) > 1e-6 * dt_med:
        if np.any(dt <= 0):
            return Rejected(key, "bad_time", f"{label}: time_s is not strictly increasing")
        grid = time_s[0] + np.arange(int(np.floor((time_s[-1] - time_s[0]) / dt_med)) + 1) * dt_med
        q = np.stack([np.interp(grid, time_s, q[:, j]) for j in range(q.shape[1])], axis=1)
    span = np.ptp(q, axis=0)
    if np.all(span < flat_tol_rad):
        return Rejected(key, "flat", f"{label}: every joint moves less than normalize.flat_tol_rad={flat_tol_rad} rad")
    return JointTrial(key=key, q_rad=np.ascontiguousarray(q), dt_s=dt_med)
