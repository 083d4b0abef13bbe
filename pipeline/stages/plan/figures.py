"""Fig. 10/11-like PNGs of the plan stage: joint angles and speeds per DoF.

Drawn from ``trajectories.parquet`` (speeds by central differences of the
sampled positions; matplotlib's Agg backend, no display needed). Used by the
stage and by :mod:`pipeline.stages.plan.summary` for the job folders of a
sweep.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config.plan import Task
from pipeline.core.io.files import atomic_path
from pipeline.core.vocabulary.columns import JOINT_COLUMNS


def _speeds(time_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.gradient(q, time_s, axis=0)


def plot_task(traj: pd.DataFrame, task: str, placement: str, variant: str, path: Path) -> bool:
    """Fig. 10-like: angles (top) and speeds (bottom) per DoF, one line per obstacle count."""
    sel = traj[(traj.task == task) & (traj.placement == placement) & (traj.variant == variant)]
    if sel.empty:
        return False
    lines = [(f"{n} obs", g) for n, g in sel.groupby("n_obstacles")]
    _plot_angles_and_speeds(lines, path, f"{task}: joint angles and speeds ({placement}, {variant})",
                            ("angle (rad)", "speed (rad/s)"), legend_dof=0, legend_size=7)
    return True


def plot_overview(traj: pd.DataFrame, placement: str, variant: str, path: Path) -> bool:
    """Fig. 11-like: every task's obstacle scenarios, angles (top) and speeds (bottom) per DoF."""
    sel = traj[(traj.placement == placement) & (traj.variant == variant) & (traj.n_obstacles > 0)]
    if sel.empty:
        return False
    lines = [(f"{task} {n} obs", g) for (task, n), g in sel.groupby(["task", "n_obstacles"])]
    _plot_angles_and_speeds(lines, path,
                            f"Obstacle scenarios: joint angles (A) and speeds (B) ({placement}, {variant})",
                            ("A: angle (rad)", "B: speed (rad/s)"), legend_dof=6, legend_size=6, lw=1)
    return True


def _plot_angles_and_speeds(
    lines: list[tuple[str, pd.DataFrame]],
    path: Path,
    title: str,
    ylabels: tuple[str, str],
    *,
    legend_dof: int,
    legend_size: int,
    **style,
) -> None:
    """A 2 x 7 figure: each (label, samples of one motion) of ``lines`` as angles (top) and speeds (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 7, figsize=(18, 5), sharex=True)
    for label, g in lines:
        g = g.sort_values("sample")
        t = g.time_s.to_numpy()
        q = g[list(JOINT_COLUMNS)].to_numpy()
        v = _speeds(t, q)
        for j in range(7):
            axes[0, j].plot(t, q[:, j], label=label, **style)
            axes[1, j].plot(t, v[:, j], **style)
    for j in range(7):
        axes[0, j].set_title(f"dof {j + 1}")
        axes[1, j].set_xlabel("time (s)")
    axes[0, 0].set_ylabel(ylabels[0])
    axes[1, 0].set_ylabel(ylabels[1])
    axes[0, legend_dof].legend(fontsize=legend_size)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")


def write_figures(out: Path, trajectories: pd.DataFrame | None) -> list[str]:
    """Fig. 11 per placement and variant, Fig. 10 per task for the main variant (``penalty``), into ``out``.

    Returns the names of the PNGs written (none without trajectories).
    """
    out = Path(out)
    names: list[str] = []
    if trajectories is None or not len(trajectories):
        return names
    main_variant = "penalty" if "penalty" in set(trajectories.variant) else None
    for placement in sorted(set(trajectories.placement)):
        for variant in sorted(set(trajectories.variant) - {"free"}):
            if plot_overview(trajectories, placement, variant, out / f"fig11_{placement}_{variant}.png"):
                names.append(f"fig11_{placement}_{variant}.png")
            if variant != (main_variant or variant):
                continue
            for task in map(str, Task):
                name = f"fig10_{task}_{placement}_{variant}.png"
                if plot_task(trajectories, task, placement, variant, out / name):
                    names.append(name)
    return names
