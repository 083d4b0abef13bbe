"""The evaluation's figures, beside ``report.md``.

* ``evaluate_trials.png``: human against the methods for a few held-out
  trials. One row per trial (spread over the tasks): the joint the human
  moved most (angle against time, rad) and the joint-speed norm (rad/s), the
  human and each method (per-task grouping, and the baselines) in its colour
  in the recordings (:func:`method_rgb`).
* ``evaluate_rmse.png``: the distributions over trials of each method's joint
  RMSE (deg) and hand-path RMSE (mm), box plots (median, quartiles, 1.5 IQR
  whiskers), the human floors shaded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config.evaluate import HUMAN
from pipeline.core.io.files import atomic_path
from pipeline.core.runs.rrlog import method_color
from pipeline.core.vocabulary.types import FloatArray

FIGURE_FILE = "evaluate_trials.png"
DISTRIBUTION_FILE = "evaluate_rmse.png"


def method_rgb(method: str) -> tuple[float, float, float]:
    """A method's colour in the figures, as matplotlib takes it: the recordings'
    (:func:`~pipeline.core.runs.rrlog.method_color`), so a method looks the same in the viewer, the plots
    and their legends."""
    r, g, b = method_color(method)
    return r / 255.0, g / 255.0, b / 255.0


def _save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` as PNG (atomically) and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path


def shown_trials(keys: list[tuple[int, int, int]], n: int) -> list[tuple[int, int, int]]:
    """``n`` trials, one per task as far as they go (the first repetition of the lowest subject), in key order."""
    by_task: dict[int, tuple[int, int, int]] = {}
    for k in sorted(keys):
        by_task.setdefault(k[1], k)
    chosen = list(by_task.values())
    if not chosen:
        return []
    picks = np.unique(np.linspace(0, len(chosen) - 1, min(n, len(chosen))).round().astype(int))
    return [chosen[i] for i in picks]


def motions_by_trial(motions: list) -> dict[tuple, list]:
    """The sampled motions ``(method, basis, key, time_s, q)`` of the human, the baselines and the per-task
    grouping, per trial key (the ones the figure and the recording show)."""
    by_trial: dict[tuple, list] = {}
    for m in motions:
        if m[1] in ("", "per_task"):
            by_trial.setdefault(tuple(m[2]), []).append(m)
    return by_trial


def _speed(t: FloatArray, q: FloatArray) -> FloatArray:
    return np.linalg.norm(np.gradient(q, t, axis=0), axis=1)


def write_figure(folder: Path, results: pd.DataFrame, motions: list, n_trials: int) -> Path | None:
    """Draw the figure from the sampled ``motions`` ``(method, basis, key, time_s, q)``.

    Returns the PNG's path, or None if there is nothing to draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_trial = motions_by_trial(motions)  # the human's basis is "": always in
    trials = shown_trials([k for k, ms in by_trial.items() if any(x[0] == HUMAN for x in ms)], n_trials)
    if not trials:
        return None
    fig, axes = plt.subplots(len(trials), 2, figsize=(11, 2.6 * len(trials)), squeeze=False)
    for row, key in enumerate(trials):
        ms = by_trial[key]
        human = next(m for m in ms if m[0] == HUMAN)
        j = int(np.argmax(np.ptp(human[4], axis=0)))
        for method, _basis, _, t, q in ms:
            style = {"color": method_rgb(method), "lw": 2.5 if method == HUMAN else 1.3, "label": method}
            axes[row, 0].plot(t, q[:, j], **style)
            axes[row, 1].plot(t, _speed(t, q), **style)
        rmse = results[(results.subject == key[0]) & (results.task == key[1]) & (results.rep == key[2])
                       & (results.status == "ok") & (results.method != HUMAN) & results.basis.isin(["", "per_task"])]
        best = rmse.loc[rmse.joint_rmse_deg.idxmin()] if len(rmse) else None
        title = f"s{key[0]:02d} task {key[1]} rep {key[2]}"
        if best is not None:
            title += f": closest {best.method} ({best.joint_rmse_deg:.1f} deg)"
        axes[row, 0].set_title(f"{title}; q{j + 1}", fontsize=9)
        axes[row, 0].set_ylabel("angle (rad)")
        axes[row, 1].set_ylabel("joint-speed norm (rad/s)")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    axes[0, 1].legend(fontsize=7, loc="upper right")
    fig.suptitle("Held-out human segments against the generated motions (per-task training)", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(folder) / FIGURE_FILE)


def write_distribution_figure(folder: Path, results: pd.DataFrame) -> Path | None:
    """Draw ``evaluate_rmse.png`` from the result rows; None if no method scored a trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.stages.evaluate.statistics import labels, scored

    ok = scored(results)
    names = labels(results)
    if not names:
        return None
    panels = [("joint_rmse_deg", "joint RMSE (deg)"), ("hand_rmse_mm", "hand-path RMSE (mm)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(12, 0.35 * len(names) + 1.8), squeeze=False)
    for ax, (col, title) in zip(axes[0], panels, strict=True):
        data = [ok[ok.label == n][col].dropna().to_numpy(float) for n in names]
        shown = [i for i, d in enumerate(data) if d.size]
        if not shown:
            ax.set_visible(False)
            continue
        box = ax.boxplot([data[i] for i in shown], vert=False, patch_artist=True, widths=0.6,
                         flierprops={"markersize": 2})
        for patch, i in zip(box["boxes"], shown, strict=True):
            method = names[i].split(" ")[0]
            patch.set_facecolor(method_rgb(method))
            patch.set_alpha(0.3 if method.startswith("human") else 0.6)
        ax.set_yticks(range(1, len(shown) + 1), [names[i] for i in shown], fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(title)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle("Held-out segments: distribution over trials per method (human floors shaded)", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(folder) / DISTRIBUTION_FILE)
