"""The plan report: the paper's Tables 3 and 4 from ``results.parquet``, beside the paper's values.

Writes ``report.md`` (the figures of :mod:`pipeline.stages.plan.figures` are
linked from it). Used by the stage and by :mod:`pipeline.stages.plan.summary`
for the job folders of a sweep.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config.plan import Task
from pipeline.core.io.files import atomic_path
from pipeline.core.vocabulary.tasks import TaskTable

TASKS = tuple(str(t) for t in Task)


def _paper(paper: dict, *keys, default=None):
    node: Any = paper
    for k in keys:
        if not isinstance(node, dict) or str(k) not in {str(x) for x in node}:
            return default
        node = {str(x): v for x, v in node.items()}[str(k)]
    return node


def _fmt_list(values, digits: int = 1) -> str:
    if values is None or len(values) == 0:
        return "-"
    vals = [f"{float(v):.{digits}f}" for v in values]
    return vals[0] if len(vals) == 1 else "(" + ", ".join(vals) + ")"


def _row(df: pd.DataFrame, task: str, n: int, placement: str, variant: str) -> pd.Series | None:
    sel = df[(df.task == task) & (df.n_obstacles == n) & (df.placement == placement) & (df.variant == variant)]
    return None if sel.empty else sel.iloc[0]


def table3(df: pd.DataFrame, paper: dict, placement: str, variant: str) -> str:
    """Markdown Table 3: M enrolled per obstacle count and task, ``ours (paper)``; ``x`` marks a failed row."""
    lines = ["| Number of obstacles | " + " | ".join(f"Task {t[1]}" for t in TASKS) + " |",
             "|---|" + "---|" * len(TASKS)]
    for n in (0, 1, 2):
        cells = []
        for t in TASKS:
            r = _row(df, t, n, placement, variant)
            p = _paper(paper, "M", t, n, default="?")
            if r is None:
                cells.append(f"- ({p})")
            else:
                mark = "" if r.status == "ok" else " x"
                cells.append(f"{int(r.M)}{mark} ({p})")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table4(df: pd.DataFrame, paper: dict, placement: str, variant: str) -> str:
    """Markdown Table 4: min distance (mm) without / with OA, ours then the paper's, per obstacle."""
    head = "| | 1 Obs Without OA | 1 Obs With OA | 2 Obs Without OA | 2 Obs With OA | radii (mm) |"
    lines = [head, "|---|---|---|---|---|---|"]
    for t in TASKS:
        cells = []
        radii = []
        for n in (1, 2):
            r = _row(df, t, n, placement, variant)
            pw = _paper(paper, "min_distance_without_oa", t, n)
            pa = _paper(paper, "min_distance_with_oa", t, n)
            if r is None:
                cells += [f"- / {_fmt_list(pw)}", f"- / {_fmt_list(pa)}"]
                continue
            mark = "" if r.status == "ok" else " x"
            cells += [f"{_fmt_list(r.min_distance_free_mm)} / {_fmt_list(pw)}",
                      f"{_fmt_list(r.min_distance_mm)}{mark} / {_fmt_list(pa)}"]
            radii.append(_fmt_list([o[3] for o in r.obstacles], 0))
        lines.append(f"| {t} | " + " | ".join(cells) + f" | {'; '.join(radii)} |")
    return "\n".join(lines)


def variants_table(df: pd.DataFrame, placement: str) -> str:
    """The two variants side by side per obstacle scenario: M, distances, start/goal error, runtime."""
    variants = [v for v in ("penalty", "exact") if v in set(df.variant)]
    head = ("| scenario | " + " | ".join(f"{v}: M, min distance (mm), max start/goal error (rad), ms" for v in variants)
            + " |")
    lines = [head, "|---|" + "---|" * len(variants)]
    for t in TASKS:
        for n in (1, 2):
            cells = []
            for v in variants:
                r = _row(df, t, n, placement, v)
                if r is None:
                    cells.append("-")
                    continue
                err = max(r.start_error_rad, r.goal_error_rad)
                mark = "" if r.status == "ok" else " x"
                cells.append(f"{int(r.M)}, {_fmt_list(r.min_distance_mm)}, {err:.1e}, {1e3 * r.runtime_s:.1f}{mark}")
            lines.append(f"| {t} / {n} obs | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def global_table(df: pd.DataFrame) -> str:
    """Multistart search against the local solve (only rows where it ran)."""
    g = df[np.isfinite(df.cost_global.to_numpy(float))]
    if g.empty:
        return ""
    lines = ["| scenario | placement | variant | M | local cost | global cost | improvement | local ms | global ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, r in g.iterrows():
        local = r.cost_by_M[int(r.M) - 1] if len(r.cost_by_M) >= int(r.M) > 0 else float("nan")
        imp = (local - r.cost_global) / local if local > 0 else float("nan")
        lines.append(f"| {r.task} / {r.n_obstacles} obs | {r.placement} | {r.variant} | {int(r.M)} | {local:.3e} | "
                     f"{r.cost_global:.3e} | {100 * imp:.1f} % | {1e3 * r.runtime_s:.1f} | "
                     f"{1e3 * r.runtime_global_s:.1f} |")
    return "\n".join(lines)


def details_table(df: pd.DataFrame) -> str:
    """Every row: status, errors, runtime, cost reduction share and human-likeness figures."""
    cols = ["task", "n_obstacles", "placement", "variant", "status", "M", "start_error_rad", "goal_error_rad",
            "runtime_s", "first_component_share", "jerk_norm_rad", "log_dimensionless_jerk", "sparc",
            "speed_peaks", "speed_min_jerk_r2", "end_speed_rad_s", "min_duration_s", "message"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, float):
                cells.append("nan" if not np.isfinite(v) else (f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"))
            elif isinstance(v, (list, np.ndarray)):
                cells.append(",".join(str(int(x)) for x in v))
            else:
                cells.append(str(v).replace("|", "/"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measured_summary(df: pd.DataFrame, paper: dict) -> str:
    """The headline figures in prose, beside the paper's where it gives them.

    Per placement and variant: obstacle scenarios cleared (and hit by the free
    motion), the largest start/goal error, rows ok, the first component's
    share of the cost reduction and the runtimes; then the jerk norm of the
    rows that are ok.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN groups (every row failed) print nan
        return _measured_summary(df, paper)


def _measured_summary(df: pd.DataFrame, paper: dict) -> str:
    out = []
    for (placement, variant), g in df.groupby(["placement", "variant"], sort=True):
        obs = g[g.n_obstacles > 0]
        if obs.empty:
            continue
        cleared = int(obs.cleared.sum())
        hit = int(obs.free_hits.sum())
        err = np.nanmax(np.maximum(g.start_error_rad.to_numpy(float), g.goal_error_rad.to_numpy(float)))
        share = obs.first_component_share.to_numpy(float)
        rt = obs.runtime_s.to_numpy(float)
        paper_share = 100 * float(_paper(paper, "first_component_share", default=np.nan))
        out.append(
            f"- **{placement} / {variant}**: {cleared}/{len(obs)} obstacle scenarios cleared with avoidance, "
            f"{hit}/{len(obs)} hit by the free motion; max start/goal error {err:.2e} rad; "
            f"{int((g.status == 'ok').sum())}/{len(g)} rows ok; first-component share of the cost reduction "
            f"median {np.nanmedian(share) * 100:.1f} % (paper {paper_share:.0f} %); "
            f"runtime median {np.nanmedian(rt) * 1e3:.1f} ms, max {np.nanmax(rt) * 1e3:.1f} ms."
        )
    ok = df[df.status == "ok"]
    if len(ok):
        jn = ok.jerk_norm_rad.to_numpy(float)
        pj = _paper(paper, "jerk_norm_rad", default=[np.nan, np.nan])
        out.append(f"- jerk norm (1 ms time base): {np.nanmean(jn):.3g} +- {np.nanstd(jn):.3g} rad, "
                   f"max {np.nanmax(jn):.3g} (paper {pj[0]:.3g} +- {pj[1]:.3g} rad, always < 5e-7)")
    return "\n".join(out)


def fitted_tasks(trials_per_task: Mapping[int, int], tasks: TaskTable) -> str:
    """``task 101 pour water (kitchen): 12 trials; ...``: a basis's tasks by the dataset's names and classes."""
    parts = []
    for t, n in sorted(trials_per_task.items()):
        info = tasks.get(int(t))
        parts.append(f"task {t} {info.name} ({info.class_label}): {n} trials" if info is not None
                     else f"task {t}: {n} trials")
    return "; ".join(parts)


def render_markdown(df: pd.DataFrame, paper: dict, *, basis_label: str = "", figures: Sequence[str] = (),
                    basis_tasks: str = "") -> str:
    """The report's Markdown: summary, the variants side by side, Tables 3 and 4, every row, figures.

    ``basis_tasks``: the tasks the basis was fitted on, by the dataset's names and classes.
    """
    parts = ["# Planning experiments (paper Tables 3 and 4)", ""]
    if basis_label:
        parts += [f"Basis: `{basis_label}`.", ""]
    if basis_tasks:
        parts += [f"Fitted on: {basis_tasks}.", ""]
    parts += ["Cells are `ours (paper)` for Table 3 and `ours / paper` for Table 4; `x` marks a failed row "
              "(see the details). Distances are from each obstacle centre to the nearest arm segment over the "
              "whole motion (mm); an obstacle is cleared when that distance exceeds its radius.", "",
              "## Summary", "", measured_summary(df, paper), ""]
    for placement in sorted(set(df.placement)):
        parts += [f"## Placement `{placement}`: the two variants side by side", "", variants_table(df, placement), ""]
    for (placement, variant), _ in df.groupby(["placement", "variant"], sort=True):
        parts += [f"## Placement `{placement}`, variant `{variant}`", "",
                  "### Table 3: functional principal components enrolled by Algorithm 1", "",
                  table3(df, paper, placement, variant), "",
                  "### Table 4: minimum distance (mm) between the arm and the obstacles", "",
                  table4(df, paper, placement, variant), ""]
    gt = global_table(df)
    if gt:
        parts += ["## Global search (multistart) against the local solve", "", gt, ""]
    parts += ["## All rows", "", details_table(df), ""]
    if figures:
        parts += ["## Figures", "", *(f"![{f}]({f})" for f in figures), ""]
    return "\n".join(parts)


def write_report(
    out: Path,
    results: pd.DataFrame,
    paper: dict,
    *,
    figures: Sequence[str] = (),
    basis_label: str = "",
    basis_tasks: str = "",
) -> Path:
    """Write ``report.md`` into ``out`` (linking the PNGs named in ``figures``); returns its path."""
    text = render_markdown(results, paper, basis_label=basis_label, figures=list(figures), basis_tasks=basis_tasks)
    path = Path(out) / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path
