"""``evaluate/report.md``: how close each method comes to the held-out human motion.

Every figure is computed here from ``results.parquet`` as written
(:mod:`pipeline.stages.evaluate.statistics`); nothing is chosen or tuned after
the fact (the settings' own choice is the ``evaluate.selection`` record the
report repeats). Medians with the interquartile range ``[q25, q75]`` over the
trials a method produced a motion for; ``wins`` counts the trials on which the
planner (with its training grouping) had the lowest joint RMSE of the
planners (the human floors are references and never win).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config.evaluate import HUMAN, REFERENCES, EvaluateConfig
from pipeline.core.io.files import atomic_path
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskTable
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.statistics import median_table, paired_tests, per_joint_table, ratio_table, row_labels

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


def _labelled(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["label"] = row_labels(df)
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
        reference = name == HUMAN or bool(g.reference.any())
        wins = "-" if reference else str(int(ok.closest.sum()))
        n_failed = int((g.status == "failed").sum())
        shown = f"{name} (human floor)" if name in REFERENCES else name  # fpca_map_personal is a planner
        lines.append(f"| {shown} | {len(ok)} | {n_failed} | " + " | ".join(cells) + f" | {wins} |")
    return lines


def _cell(value: float, fmt: str, n: int | None = None) -> str:
    if not np.isfinite(value):
        return "-"
    return fmt.format(value) + (f" ({n})" if n is not None else "")


def grouped_table(df: pd.DataFrame, by: str, metric: str = "joint_rmse_deg", fmt: str = "{:.2f}",
                  header: str = "{}") -> list[str]:
    """Markdown rows: median ``metric`` (trials) per method and value of ``by`` (task, task_class)."""
    med = median_table(df, by, metric)
    n = med.attrs["n"]
    cols = list(med.columns)
    lines = ["| method | " + " | ".join(header.format(c) + " (n)" for c in cols) + " |", "|" + "---|" * (1 + len(cols))]
    for name in med.index:
        lines.append(f"| {name} | " + " | ".join(_cell(float(med.loc[name, c]), fmt, int(n.loc[name, c]))
                                                 for c in cols) + " |")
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


def joint_table(df: pd.DataFrame) -> list[str]:
    """Markdown rows: median per-joint RMSE (deg) per method."""
    table = per_joint_table(df)
    lines = ["| method | " + " | ".join(table.columns) + " |", "|" + "---|" * (1 + len(table.columns))]
    for name in table.index:
        lines.append(f"| {name} | " + " | ".join(_cell(float(v), "{:.2f}") for v in table.loc[name]) + " |")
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
    """Markdown rows: each method's median joint RMSE and its ratio to human_repeat, min_jerk and promp."""
    table = ratio_table(df)
    refs = [c.removeprefix("over_") for c in table.columns if c.startswith("over_")]
    lines = ["| method | trials | median joint RMSE (deg) | " + " | ".join(f"/ {r}" for r in refs) + " |",
             "|" + "---|" * (3 + len(refs))]
    for name, row in table.iterrows():
        lines.append(f"| {name} | {int(row.trials)} | {row.median_deg:.2f} | "
                     + " | ".join(_cell(float(row[f"over_{r}"]), "{:.2f}") for r in refs) + " |")
    return lines


def _p(value: float) -> str:
    return "-" if not np.isfinite(value) else (f"{value:.1e}" if value < 1e-3 else f"{value:.3f}")


def wilcoxon_table(df: pd.DataFrame) -> list[str]:
    """Markdown rows: per method pair, pairs, medians, median paired difference and the Wilcoxon p-value."""
    tests = paired_tests(df)
    lines = ["| a | b | pairs | median a (deg) | median b (deg) | median a - b (deg) | p |",
             "|---|---|---|---|---|---|---|"]
    for r in tests.itertuples():
        lines.append(f"| {r.a} | {r.b} | {r.n_pairs} | {_cell(r.median_a, '{:.2f}')} | {_cell(r.median_b, '{:.2f}')} "
                     f"| {_cell(r.median_difference, '{:+.2f}')} | {_p(r.p_value)} |")
    return lines


def selection_table(settings: EvaluateConfig) -> list[str]:
    """Markdown rows of ``evaluate.selection``: how each setting was chosen (empty when none is recorded)."""
    if not settings.selection:
        return []
    lines = ["| setting | candidates tried (median joint RMSE, deg) | chosen | criterion |", "|---|---|---|---|"]
    for s in settings.selection:
        lines.append(f"| `{s.setting}` | {s.candidates} | {s.chosen} | {s.criterion} |")
    return lines


def summary_lines(df: pd.DataFrame) -> list[str]:
    """One line per method for the log: median joint RMSE and wins (references: none)."""
    ok = _labelled(df[(df.method != HUMAN) & (df.status == "ok")])
    return [f"{name}: median joint RMSE {ok[ok.label == name].joint_rmse_deg.median():.2f} deg over "
            f"{int((ok.label == name).sum())} trials, "
            + ("a human floor (reference)" if ok[ok.label == name].reference.any()
               else f"{int(ok[ok.label == name].closest.sum())} wins")
            for name in _order(ok)]


def write_report(folder: Path, df: pd.DataFrame, *, dataset: str, synthetic: bool, settings: EvaluateConfig,
                 n_rejected: int, rejected: dict[str, int], figure: Path | None, runtime_s: float,
                 skipped: Sequence[tuple[TrialKey, str, str]] = (), distributions: Path | None = None,
                 tasks: TaskTable = PAPER_TASKS, notes: Sequence[str] = ()) -> Path:
    """Write ``<folder>/report.md`` (see the module docstring).

    ``skipped``: ``(key, method, reason)`` of the trials a method has no row for; ``distributions``:
    the figure of the RMSE distributions, if drawn; ``tasks``: the dataset's tasks and classes;
    ``notes``: what the stage changed from the settings (a capped ``evaluate.personal_k``), listed
    under "Not scored".
    """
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
        "which it came closest (lowest joint RMSE of every planner and grouping).",
        "- **Human floors** (references, not planners; `reference` in the rows): `human_repeat`, the same person's "
        "other repetitions of the task, and `human_others`, the mean of the training people's segments of the task, "
        "each time-normalised onto the scored segment and endpoint-corrected by a linear blend "
        "(`human_repeat`: the median over the repetitions).",
    ]
    if synthetic:
        lines += ["- **Note**: the synthetic motions are built from minimum-jerk sub-movements "
                  "(`pipeline/stages/synth/motion.py`), which favours `min_jerk` here; recorded data "
                  "(`dataset=ue_adl`) is the test that answers the question."]
    lines += ["", "## Per method", "", *method_table(df), "",
              "## Median joint RMSE against the human floor and the baselines", "",
              "Each method's median joint RMSE over that of `human_repeat`, `min_jerk` and `promp` (of the same "
              "grouping); below 1: closer.", "", *ratios(df)]
    lines += ["", "## Paired tests", "",
              "Per pair of methods, the two-sided Wilcoxon signed-rank test of joint RMSE over the trials both "
              "scored (`scipy.stats.wilcoxon`); the median paired difference a - b below 0: a came closer.", "",
              *wilcoxon_table(df)]
    lines += ["", "## Median joint RMSE (deg) per task class", "", *class_table(df, tasks)]
    lines += ["", "## Tasks", "", *task_lines(df, tasks)]
    lines += ["", "## Median joint RMSE (deg) per task", "", *grouped_table(df, "task", header="task {}")]
    lines += ["", "## Median RMSE (deg) per joint", "", *joint_table(df)]
    lines += ["", "## Median hand-path RMSE (mm) per task", "",
              "The hand centre by forward kinematics of the subject's calibrated arm, RMS distance over the segment.",
              "", *grouped_table(df, "task", metric="hand_rmse_mm", fmt="{:.1f}", header="task {}")]
    if distributions is not None:
        lines += ["", f"![joint and hand RMSE distributions per method]({distributions.name})"]
    chosen = selection_table(settings)
    if chosen:
        lines += ["", "## How the settings were chosen", "", settings.selection_note or "", "", *chosen]
    if skipped or notes:
        lines += ["", "## Not scored", "", *(f"- {note}" for note in notes)]
        by_method: dict[str, list[str]] = {}
        for _, method, why in skipped:
            by_method.setdefault(method, []).append(why)
        for method, whys in by_method.items():
            lines.append(f"- {method}: {len(whys)} trial(s) without a row; first: {whys[0]}")
    labelled = _labelled(df)
    noted = labelled[(labelled.status == "ok") & (labelled.message.fillna("") != "")
                     & ~labelled.reference.fillna(False).astype(bool)]
    if len(noted):
        lines += ["", "## Notes", ""]
        for name, g in noted.groupby("label", sort=False):
            lines.append(f"- {name}: {len(g)} trial(s); first: {g.message.iloc[0]}")
    failed = labelled[labelled.status == "failed"]
    if len(failed):
        lines += ["", "## Failures", ""]
        for name, g in failed.groupby("label", sort=False):
            lines.append(f"- {name}: {len(g)} trial(s); first: {g.message.iloc[0]}")
    if figure is not None:
        lines += ["", f"![human against the methods]({figure.name})"]
    lines += ["", f"Computed in {runtime_s:.1f} s.", ""]
    path = Path(folder) / REPORT_FILE
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path
