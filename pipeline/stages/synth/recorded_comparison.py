"""Check the synthetic task scripts against real recorded movement (UE-ADL data).

``shared/data/ue_adl`` holds Vicon recordings of drinking (D), combing hair (C),
forward reaching (F) and reaching across (A) with the joint angles that the
database's authors computed (degrees, trimmed to movement onset/offset at 3 %
of peak finger speed). Their joint conventions are not ours, so only
quantities that mean the same in both are compared:

* duration of the movement (onset to offset at 3 % of peak hand speed),
* elbow flexion excursion (max - min, deg): elbow flexion is one angle in both,
* peak elbow flexion speed (deg/s),

and, as a looser check of overall magnitude, the largest excursion and
peak speed over all joints. Pairs: drinking <-> task 12 (glass), combing <->
task 17 (hat onto the head), forward reaching <-> the first reach of task 9
(pointing ahead). Reaching across has no counterpart: no synthetic task starts
with a reach across the body.

Run ``python -m pipeline.stages.synth.recorded_comparison`` for the table.
:func:`angle_files` and :func:`read_angles` also serve ``python -m
pipeline.recorded_check`` (identified angles against the database's own).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.types import FloatArray

ANGLE_FILE = re.compile(r"^(ADL\d{3})([ACDF])([LR])(\d)angles\.csv$")
ELBOW_COLUMN = "elbow flexion-extension"
SHOULDER_COLUMN = "Shoulder flexion-extension"
#: The fingertip's speed (the onset/offset criterion); its unit is not stated (about 1/52 of mm/s).
FINGER_SPEED_COLUMN = "Finger Velocity"
# Columns 4.. of the angle files are the arm's joint angles (the first is finger velocity,
# then three shoulder-girdle angles, which our model has no counterpart for).
FIRST_ARM_COLUMN = 4
METRICS = ("duration_s", "elbow_excursion_deg", "elbow_peak_speed_deg_s", "max_excursion_deg", "max_peak_speed_deg_s")


@dataclass(frozen=True)
class TaskPair:
    """A recorded task and the synthetic task (or part of it) that resembles it."""

    recorded: str
    synthetic_task: int
    window: str  # "whole" trial or "first_reach"
    description: str


PAIRS = (
    TaskPair("D", 12, "whole", "drinking vs 12 glass (reach, drink, put back)"),
    TaskPair("C", 17, "whole", "combing hair vs 17 hat onto the head"),
    TaskPair("F", 9, "first_reach", "forward reach vs 9 pointing ahead (reach phase)"),
)


def _metrics(angles_rad: FloatArray, elbow_column: int, rate_hz: float) -> dict[str, float]:
    speed = np.abs(np.gradient(angles_rad, 1.0 / rate_hz, axis=0))
    return {
        "duration_s": (angles_rad.shape[0] - 1) / rate_hz,
        "elbow_excursion_deg": float(np.rad2deg(np.ptp(angles_rad[:, elbow_column]))),
        "elbow_peak_speed_deg_s": float(np.rad2deg(speed[:, elbow_column].max())),
        "max_excursion_deg": float(np.rad2deg(np.ptp(angles_rad, axis=0).max())),
        "max_peak_speed_deg_s": float(np.rad2deg(speed.max())),
    }


def angle_files(ue_adl_dir: Path, side: str | None = None) -> dict[tuple[int, str, str, int], Path]:
    """The database's angle files under ``ue_adl_dir``, keyed by (participant, task letter, side, trial).

    ``side`` (``"L"`` or ``"R"``) keeps one arm's files; None keeps both.
    """
    found = {}
    for path in sorted(Path(ue_adl_dir).glob("ADL*/*angles.csv")):
        m = ANGLE_FILE.match(path.name)
        if m and (side is None or m.group(3) == side):
            found[(int(m.group(1)[3:]), m.group(2), m.group(3), int(m.group(4)))] = path
    return found


def read_angles(path: Path) -> pd.DataFrame:
    """One angle file (degrees; the finger speed in the first column), checked.

    Raises
    ------
    DataError
        Naming the file, if it lacks the elbow or shoulder column or holds a
        non-numeric or missing value.
    """
    df = pd.read_csv(path)
    missing = [c for c in (FINGER_SPEED_COLUMN, ELBOW_COLUMN, SHOULDER_COLUMN) if c not in df.columns]
    if missing:
        raise DataError(f"{path}: no column(s) {missing}")
    values = df.apply(pd.to_numeric, errors="coerce")
    if len(values) == 0 or not np.all(np.isfinite(values.to_numpy(dtype=float))):
        raise DataError(f"{path}: non-numeric or missing values (or no rows)")
    return values


def recorded_metrics(ue_adl_dir: Path, side: str = "R", rate_hz: float = 100.0) -> pd.DataFrame:
    """Metrics of every recorded trial of one arm side (right by default, as our model)."""
    files = angle_files(ue_adl_dir, side)
    if not files:
        raise DataError(f"no UE-ADL angle files (ADLnnnXYkangles.csv) of side {side} under {ue_adl_dir}")
    rows = []
    for (participant, task, _, trial), path in files.items():
        df = read_angles(path)
        angles = np.deg2rad(df.iloc[:, FIRST_ARM_COLUMN:].to_numpy(dtype=float))
        elbow = list(df.columns[FIRST_ARM_COLUMN:]).index(ELBOW_COLUMN)
        rows.append({"participant": f"ADL{participant:03d}", "task": task, "trial": trial,
                     **_metrics(angles, elbow, rate_hz)})
    return pd.DataFrame(rows)


def movement_window(q_rad: FloatArray, rate_hz: float, window: str, threshold: float = 0.03) -> slice:
    """Frames of the movement: onset/offset at ``threshold`` of peak hand speed.

    ``first_reach`` ends at the first return of the hand speed below 10 % of
    its peak after the first time it exceeds half of it (the end of the first
    sub-movement).
    """
    hand = forward_kinematics(q_rad, ArmGeometry()).hand_mm
    speed = np.linalg.norm(np.gradient(hand, 1.0 / rate_hz, axis=0), axis=1)
    moving = np.flatnonzero(speed > threshold * speed.max())
    start, stop = int(moving[0]), int(moving[-1]) + 1
    if window == "first_reach":
        local = speed[start:stop]
        rise = int(np.argmax(local > 0.5 * local.max()))
        below = np.flatnonzero(local[rise:] < 0.1 * local.max())
        if below.size:
            stop = start + rise + int(below[0]) + 1
    elif window != "whole":
        raise ValueError(f"unknown window {window!r}")
    return slice(start, stop)


def synthetic_metrics(trials: list[tuple[int, FloatArray]], rate_hz: float, pairs=PAIRS) -> pd.DataFrame:
    """Metrics of synthetic trials given as (task, q_rad (n, 7)) for the paired tasks."""
    windows = {p.synthetic_task: p.window for p in pairs}
    rows = []
    for task, q in trials:
        if task not in windows:
            continue
        sl = movement_window(q, rate_hz, windows[task])
        rows.append({"task": task, **_metrics(q[sl], 3, rate_hz)})
    return pd.DataFrame(rows)


def comparison_table(recorded: pd.DataFrame, synthetic: pd.DataFrame, pairs=PAIRS) -> pd.DataFrame:
    """Median [min, max] of each metric, recorded beside synthetic, per task pair."""
    rows = []
    for pair in pairs:
        rec = recorded[recorded["task"] == pair.recorded]
        syn = synthetic[synthetic["task"] == pair.synthetic_task]
        if rec.empty or syn.empty:
            continue
        for metric in METRICS:
            rows.append({
                "pair": pair.description, "metric": metric,
                "recorded_median": rec[metric].median(), "recorded_min": rec[metric].min(),
                "recorded_max": rec[metric].max(), "synthetic_median": syn[metric].median(),
                "synthetic_min": syn[metric].min(), "synthetic_max": syn[metric].max(),
                "n_recorded": len(rec), "n_synthetic": len(syn),
            })
    return pd.DataFrame(rows)


def main() -> None:  # pragma: no cover - a report for people
    import argparse

    from pipeline.config import compose_config, resolve_config
    from pipeline.stages.synth.library import generate_trials, marker_model, task_library

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subjects", type=int, default=33)
    parser.add_argument("--ue-adl", type=Path, default=Path("../shared/data/ue_adl"))
    args = parser.parse_args()
    cfg = resolve_config(compose_config([f"dataset.subjects={args.subjects}"]))
    library, model = task_library(cfg), marker_model(cfg)
    tasks = sorted({p.synthetic_task for p in PAIRS})
    trials = []
    for s in range(1, args.subjects + 1):
        pairs = [(t, r) for t in tasks for r in range(1, int(cfg.dataset.reps) + 1)]
        trials += [(t.task, t.q_rad) for t in generate_trials(cfg, s, pairs, library, model)]
    table = comparison_table(recorded_metrics(args.ue_adl), synthetic_metrics(trials, float(cfg.synth.rate_hz)))
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.float_format", "{:.1f}".format):
        print(table.drop(columns=["n_recorded", "n_synthetic"]).to_string(index=False))
        print(f"\nrecorded trials per pair: {table.groupby('pair')['n_recorded'].first().to_dict()}")
        print(f"synthetic trials per pair: {table.groupby('pair')['n_synthetic'].first().to_dict()}")


if __name__ == "__main__":  # pragma: no cover
    main()
