"""``evaluate/report.md``: how close each method comes to the held-out human motion.

Every figure is computed here from ``results.parquet`` as written; nothing is
chosen or tuned after the fact. Medians with the interquartile range
``[q25, q75]`` over the trials a method produced a motion for; ``wins`` counts
the trials on which the method (with its training grouping) had the lowest
joint RMSE of all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config.evaluate import HUMAN, EvaluateConfig
from pipeline.core.io.files import atomic_path
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskTable

REPORT_FILE = "report.md"

#: (column, header, format) of the main table.
COLUMNS = (
    ("joint_rmse_deg", "joint RMSE (deg)", "{:.2f}"),
    ("hand_rmse_mm", "hand RMSE (mm)", "{:.1f}"),
    ("speed_correlation", "speed-profile r", "{:.3f}"),
    ("goal_error_rad", "goal error (rad)", "{:.1e}"),
    ("jerk_norm_rad", "jerk norm (rad)", "{:.2e}"),
    ("sparc", "SPARC", "{:.2f}"),
    ("speed_peaks", "speed peaks", "{:.0f}"),
)


def label(method: str, basis: str) -> str:
    """``fpca_map (per_task)`` for a learned method, the bare name otherwise."""
    return f"{method} ({basis})" if basis else method


def _labelled(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["label"] = [label(m, b) for m, b in zip(df.method, df.basis, strict=True)]
    return df


def _order(df: pd.DataFrame) -> list[str]:
    """Labels in the order the results list them (human first)."""
    return list(dict.fromkeys(df.label))


def _median_iqr(values: pd.Series, fmt: str) -> str:
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "-"
    q25, q50, q75 = np.percentile(v, [25, 50, 75])
    return f"{fmt.format(q50)} [{fmt.format(q25)}, {fmt.format(q75)}]"


def method_table(df: pd.DataFrame) -> list[str]:
    """Markdown rows: per method, trials, failures, median [IQR] of each figure, wins."""
    df = _labelled(df)
    head = "| method | trials | failed | " + " | ".join(h for _, h, _ in COLUMNS) + " | wins |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for name in _order(df):
        g = df[df.label == name]
        ok = g[g.status == "ok"]
        cells = []
        for col, _, fmt in COLUMNS:
            if name == HUMAN and col in ("joint_rmse_deg", "hand_rmse_mm", "speed_correlation", "goal_error_rad"):
                cells.append("(reference)")
            else:
                cells.append(_median_iqr(ok[col], fmt))
        wins = "-" if name == HUMAN else str(int(ok.closest.sum()))
        n_failed = int((g.status == "failed").sum())
        lines.append(f"| {name} | {len(ok)} | {n_failed} | " + " | ".join(cells) + f" | {wins} |")
    return lines


def class_table(df: pd.DataFrame, tasks: TaskTable = PAPER_TASKS) -> list[str]:
    """Markdown rows: median joint RMSE (deg) per method and task class.

    The classes are the dataset's (``tasks``, a lab's own included); a task of no class
    is grouped alone, in a column of its own named by the task.
    """
    df = _labelled(df[(df.method != HUMAN) & (df.status == "ok")])
    present = set(df.task_class.dropna())
    columns = [(f"{c} (n trials)", df.task_class == c) for c in tasks.classes if c in present]
    columns += [(f"{c} (n trials)", df.task_class == c) for c in sorted(present - set(tasks.classes))]
    unclassed = df.task_class.isna()
    for t in sorted(set(df.task[unclassed])):
        info = tasks.get(int(t))
        name = f"task {t} {info.name}" if info is not None else f"task {t}"
        columns.append((f"{name}, no class (n trials)", unclassed & (df.task == t)))
    lines = ["| method | " + " | ".join(h for h, _ in columns) + " |", "|" + "---|" * (1 + len(columns))]
    for name in _order(df):
        mine = df.label == name
        cells = []
        for _, member in columns:
            v = df[mine & member].joint_rmse_deg
            cells.append(f"{v.median():.2f} ({len(v)})" if len(v) else "-")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def task_lines(df: pd.DataFrame, tasks: TaskTable = PAPER_TASKS) -> list[str]:
    """One line per task evaluated: its id, name and class (the dataset's task table) and its held-out trials."""
    human = df[df.method == HUMAN]
    lines = []
    for t, n in human.groupby("task").size().items():
        info = tasks.get(int(t))
        what = f"{info.name} ({info.class_label})" if info is not None else "(not in the dataset's task table)"
        lines.append(f"- task {int(t)}: {what}, {int(n)} trial(s)")
    return lines


def ratios(df: pd.DataFrame) -> list[str]:
    """Median joint RMSE of each fPC method against min_jerk and promp of the same grouping (ratio < 1: closer)."""
    ok = _labelled(df[(df.method != HUMAN) & (df.status == "ok")])
    med = ok.groupby("label").joint_rmse_deg.median()
    lines = []
    for fpc in ("fpca_map", "fpca_closed_form"):
        for basis in sorted(ok[ok.method == fpc].basis.unique()):
            mine = med.get(label(fpc, basis))
            for other in ("min_jerk", label("promp", basis)):
                if mine is not None and other in med and med[other] > 0:
                    lines.append(f"- {label(fpc, basis)} / {other}: {mine:.2f} / {med[other]:.2f} deg = "
                                 f"**{mine / med[other]:.2f}**")
    return lines


def summary_lines(df: pd.DataFrame) -> list[str]:
    """One line per method for the log: median joint RMSE and wins."""
    ok = _labelled(df[(df.method != HUMAN) & (df.status == "ok")])
    return [f"{name}: median joint RMSE {ok[ok.label == name].joint_rmse_deg.median():.2f} deg over "
            f"{int((ok.label == name).sum())} trials, {int(ok[ok.label == name].closest.sum())} wins"
            for name in _order(ok)]


def write_report(folder: Path, df: pd.DataFrame, *, dataset: str, synthetic: bool, settings: EvaluateConfig,
                 n_rejected: int, rejected: dict[str, int], figure: Path | None, runtime_s: float,
                 tasks: TaskTable = PAPER_TASKS) -> Path:
    """Write ``<folder>/report.md`` (see the module docstring); ``tasks`` names the dataset's tasks and classes."""
    human = df[df.method == HUMAN]
    n_trials, n_subjects = len(human), human.subject.nunique()
    n_folds = human.fold.nunique()
    folds = "leave one subject out" if n_folds == n_subjects else f"{n_folds} folds of whole subjects"
    segment = "(motion onset to the first stop of the joint-speed norm)" if settings.segment == "first_stop" \
        else "(whole trial)"
    reasons = f" ({', '.join(f'{k}: {v}' for k, v in sorted(rejected.items()))})" if rejected else ""
    lines = [
        f"# Is it human-like? Planned motions against held-out human motion: `{dataset}`",
        "",
        f"{n_trials} held-out human segments of {n_subjects} subjects; protocol: {folds} "
        f"(`evaluate.folds={settings.folds}`). For each segment, every method generates a motion between the segment's "
        "start and goal poses over its duration, sampled at its own sample times, using only the other subjects' "
        "data; each number compares that motion with the human's.",
        "",
        f"- **Segment**: `{settings.segment}` {segment}; {n_rejected} trial(s) without a usable segment{reasons}.",
        f"- **Training groups**: `per_task` learns from the training segments of the held-out trial's task "
        f"(its task class, then all tasks, when a task has fewer than {settings.min_group_trials}; a task of no class "
        "goes straight to all tasks); `global` from all "
        "tasks (the paper's single basis). The fPC methods' bases are fitted per fold on the training segments "
        f"(normalised time, {settings.n_components} components at most).",
        "- **Figures**: joint RMSE over the segment's samples and the 7 joints (deg); hand RMSE, the RMS distance of "
        "the hand centre with the subject's calibrated arm (mm); speed-profile r, the correlation of the joint-speed "
        "norm profiles; goal error, the largest joint error at the last sample (rad); jerk norm, SPARC and peaks of "
        "the speed norm of the motion itself (finite differences; the `human` row shows the human segment's own).",
        "- Cells: median [25th, 75th percentile] over the trials a method produced a motion for; **wins**: trials on "
        "which it came closest (lowest joint RMSE of every method and grouping).",
    ]
    if synthetic:
        lines += ["- **Note**: the synthetic motions are built from minimum-jerk sub-movements "
                  "(`pipeline/stages/synth/motion.py`), which favours `min_jerk` here; recorded data "
                  "(`dataset=ue_adl`) is the test that answers the question."]
    lines += ["", "## Per method", "", *method_table(df), "", "## Median joint RMSE against the baselines", ""]
    lines += ratios(df) or ["(no fPC method and baseline both ran)"]
    lines += ["", "## Median joint RMSE (deg) per task class", "", *class_table(df, tasks)]
    lines += ["", "## Tasks", "", *task_lines(df, tasks)]
    noted = df[(df.status == "ok") & (df.message.fillna("") != "")]
    if len(noted):
        lines += ["", "## Notes", ""]
        for (m, b), g in noted.groupby(["method", "basis"]):
            lines.append(f"- {label(m, b)}: {len(g)} trial(s); first: {g.message.iloc[0]}")
    failed = df[df.status == "failed"]
    if len(failed):
        lines += ["", "## Failures", ""]
        for (m, b), g in failed.groupby(["method", "basis"]):
            lines.append(f"- {label(m, b)}: {len(g)} trial(s); first: {g.message.iloc[0]}")
    if figure is not None:
        lines += ["", f"![human against the methods]({figure.name})"]
    lines += ["", f"Computed in {runtime_s:.1f} s.", ""]
    path = Path(folder) / REPORT_FILE
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path
