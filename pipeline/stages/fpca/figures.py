"""Figures (paper Figs. 4-5) and Rerun recordings of the normalize and fpca stages.

Matplotlib runs on the Agg backend (files only, no display). The same series
go to the stages' ``.rrd`` recordings through :mod:`pipeline.core.rrlog`;
series over normalised time use the ``time`` timeline with one "second" per
unit of normalised time (t_norm in [0, 1]).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core.types import FloatArray
from pipeline.core.basis import FunctionalBasis
from pipeline.core.schemas import JOINT_COLUMNS

FIG4_FILE = "fig4_explained_variance.png"
FIG5_FILE = "fig5_components.png"


def _pyplot():
    """Matplotlib on the Agg backend, imported on first use (it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def variance_summary(evr: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean and spread over joints of each component's explained-variance ratio.

    Parameters
    ----------
    evr : array, shape (7, s_max)

    Returns
    -------
    mean, std, cumulative : arrays, shape (s_max,)
        Mean and standard deviation over joints, and the cumulative sum of
        the means (the paper's Fig. 4 line).
    """
    mean = evr.mean(axis=0)
    return mean, evr.std(axis=0), np.cumsum(mean)


def component_contributions(basis: FunctionalBasis, score_sd: FloatArray, q_bar_mean: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean trajectory and each component's signed contribution (Fig. 5).

    Parameters
    ----------
    score_sd : array, shape (7, s_max)
        Standard deviation of each component's scores (rad sqrt(t)).
    q_bar_mean : array, shape (7,)
        Mean over trials of the time-averaged posture (rad).

    Returns
    -------
    mean_traj : array, shape (7, n_samples)
        ``mean(q_bar) + S_0`` (rad).
    contribution : array, shape (7, s_max, n_samples)
        ``sd(alpha_i) * S_i`` (rad): one standard deviation of the component.
    """
    mean_traj = q_bar_mean[:, None] + basis.mean_rad
    return mean_traj, score_sd[:, :, None] * basis.components


def plot_fig4(evr: FloatArray, path: Path, title: str = "") -> Path:
    """Bars: mean explained-variance ratio over joints (+- sd); line: cumulative."""
    plt = _pyplot()
    mean, std, cum = variance_summary(evr)
    k = np.arange(1, mean.size + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    ax.bar(k, 100 * mean, color="tab:blue", label="mean over joints")
    ax.errorbar(k, 100 * mean, yerr=100 * std, fmt="none", ecolor="red", capsize=4, label="± sd over joints")
    ax.plot(k, 100 * cum, "-o", color="tab:blue", label="cumulative (means)")
    for x, c in zip(k, cum):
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
    """Rows: fPC1..fPCn; columns: joints. Black: mean; colour: mean +- contribution."""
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


def log_normalize_recording(path: Path, trials: list, result: Any, mode: str, sample_size: int) -> None:
    """``normalize.rrd``: sampled trials before and after normalisation, and the references.

    Entities: ``raw/<trial>/q*`` on the trial's own time (s),
    ``normalized/<trial>/q*`` on reference time (``t_norm * reference
    duration``, s), ``reference/<group>/q*`` (the chosen reference trials).
    """
    import rerun.blueprint as rrb

    from pipeline.core.rrlog import log_scalar_series, recording, select_trials, trial_entity

    chosen = select_trials(result.keys, mode, sample_size)
    by_key = {tr.key: tr for tr in trials}
    index = {k: i for i, k in enumerate(result.keys)}
    views = []
    for k in chosen:
        e = trial_entity(*k)
        views.append(rrb.TimeSeriesView(origin=f"raw/{e}", name=f"{e} raw"))
        views.append(rrb.TimeSeriesView(origin=f"normalized/{e}", name=f"{e} normalised"))
    blueprint = rrb.Blueprint(rrb.Grid(*views)) if views else None
    with recording(path, "pipeline-normalize", blueprint) as rec:
        for k in chosen:
            tr = by_key[k]
            e = trial_entity(*k)
            t = np.arange(tr.q_rad.shape[0]) * tr.dt_s
            log_scalar_series(rec, f"raw/{e}", t, tr.q_rad, JOINT_COLUMNS)
            i = index[k]
            log_scalar_series(rec, f"normalized/{e}", result.t_norm * result.reference_duration_s[i], result.curves[i], JOINT_COLUMNS)
        for group, k in sorted(result.references.items()):
            if k in by_key:
                tr = by_key[k]
                t = np.arange(tr.q_rad.shape[0]) * tr.dt_s
                log_scalar_series(rec, f"reference/{group}", t, tr.q_rad, JOINT_COLUMNS)


def log_fpca_recording(
    path: Path,
    tag: str,
    basis: FunctionalBasis,
    mean_traj: FloatArray,
    contribution: FloatArray,
    keys: list,
    curves: FloatArray,
    mode: str,
    sample_size: int,
) -> None:
    """``fpca.rrd``: the Fig. 4 and Fig. 5 series and sampled normalised trials.

    Entities (under ``fpca/<tag>/``): ``variance/q<j>`` (bar chart of each
    joint's explained-variance ratios), ``variance/mean``, ``variance/sd``,
    ``variance/cumulative`` (bar charts over components), ``basis/q<j>/mean``
    (mean trajectory, rad), ``basis/q<j>/S<i>`` (component, unit L2 norm),
    ``contribution/q<j>/S<i>`` (sd(alpha_i) S_i, rad) and
    ``trials/<trial>/q*`` (normalised trajectories).
    """
    import rerun as rr
    import rerun.blueprint as rrb

    from pipeline.core.rrlog import log_scalar_series, recording, select_trials, trial_entity

    root = f"fpca/{tag}"
    mean, std, cum = variance_summary(basis.explained_variance_ratio)
    blueprint = rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.BarChartView(origin=f"{root}/variance/mean", name="mean explained variance"),
                rrb.BarChartView(origin=f"{root}/variance/cumulative", name="cumulative"),
            ),
            rrb.Grid(*[rrb.TimeSeriesView(origin=f"{root}/contribution/q{j + 1}", name=f"DoF {j + 1}") for j in range(7)]),
        )
    )
    with recording(path, "pipeline-fpca", blueprint) as rec:
        for j in range(7):
            rec.log(f"{root}/variance/q{j + 1}", rr.BarChart(basis.explained_variance_ratio[j]), static=True)
        rec.log(f"{root}/variance/mean", rr.BarChart(mean), static=True)
        rec.log(f"{root}/variance/sd", rr.BarChart(std), static=True)
        rec.log(f"{root}/variance/cumulative", rr.BarChart(cum), static=True)
        t = basis.t_norm
        s_max = basis.n_components
        names = [f"S{i + 1}" for i in range(s_max)]
        for j in range(7):
            log_scalar_series(rec, f"{root}/basis/q{j + 1}", t, np.column_stack([mean_traj[j], basis.mean_rad[j]]), ["mean", "S0"])
            log_scalar_series(rec, f"{root}/basis/q{j + 1}", t, basis.components[j].T, names)
            log_scalar_series(rec, f"{root}/contribution/q{j + 1}", t, contribution[j].T, names)
        index = {k: i for i, k in enumerate(keys)}
        for k in select_trials(keys, mode, sample_size):
            log_scalar_series(rec, f"{root}/trials/{trial_entity(*k)}", t, curves[index[k]], JOINT_COLUMNS)
