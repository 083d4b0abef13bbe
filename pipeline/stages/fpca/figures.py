"""The fpca stage's figures: paper Figs. 4 (explained variance) and 5 (components).

Matplotlib runs on the Agg backend (files only, no display). The same series
go to ``fpca.rrd`` (:mod:`pipeline.stages.fpca.recording`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.core.motion.functional_pca import variance_summary
from pipeline.core.vocabulary.types import FloatArray

FIG4_FILE = "fig4_explained_variance.png"
FIG5_FILE = "fig5_components.png"


def _pyplot():
    """Matplotlib on the Agg backend, imported on first use (it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_fig4(evr: FloatArray, path: Path, title: str = "") -> Path:
    """Fig. 4: bars, the mean explained-variance ratio over joints (+- sd); line, the cumulative ratio.

    ``evr`` (7, s) holds each joint's explained-variance ratios; the PNG goes to ``path``.
    """
    plt = _pyplot()
    mean, std, cum = variance_summary(evr)
    k = np.arange(1, mean.size + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    ax.bar(k, 100 * mean, color="tab:blue", label="mean over joints")
    ax.errorbar(k, 100 * mean, yerr=100 * std, fmt="none", ecolor="red", capsize=4, label="± sd over joints")
    ax.plot(k, 100 * cum, "-o", color="tab:blue", label="cumulative (means)")
    for x, c in zip(k, cum, strict=True):
        ax.annotate(f"{100 * c:.0f}%", (x, 100 * c), textcoords="offset points", xytext=(0, 5), ha="center", fontsize=7)
    ax.set_xticks(k, [f"fPC{i}" for i in k])
    ax.set_ylabel("explained variance (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title or "Variance explained by each fPC (Fig. 4)")
    ax.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_fig5(
    t_norm: FloatArray, mean_traj: FloatArray, contribution: FloatArray, path: Path, n_show: int = 4, title: str = ""
) -> Path:
    """Fig. 5: rows fPC1..fPCn, columns the joints; black the mean, colour the mean +- contribution.

    ``t_norm`` (m,) normalised time; ``mean_traj`` (7, m) rad; ``contribution``
    (7, s, m) rad, ``sd(alpha_i) S_i`` per joint and component (plotted in deg).
    """
    plt = _pyplot()
    n_show = min(n_show, contribution.shape[1])
    fig, axes = plt.subplots(n_show, 7, figsize=(16, 2.2 * n_show + 0.6), dpi=90, sharex=True, squeeze=False)
    for i in range(n_show):
        for j in range(7):
            ax = axes[i, j]
            m = np.degrees(mean_traj[j])
            c = np.degrees(contribution[j, i])
            ax.fill_between(t_norm, m - np.abs(c), m + np.abs(c), color="0.9")
            ax.plot(t_norm, m + c, color="tab:red", lw=1, label="+ sd·S_i")
            ax.plot(t_norm, m - c, color="tab:blue", lw=1, label="− sd·S_i")
            ax.plot(t_norm, m, color="k", lw=1.5, label="mean")
            if i == 0:
                ax.set_title(f"DoF {j + 1}", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"fPC{i + 1}\n(deg)", fontsize=9)
            ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("normalised time", fontsize=8)
    axes[0, -1].legend(fontsize=6, loc="best")
    fig.suptitle(title or "Mean trajectory and signed contribution of each fPC (Fig. 5)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
