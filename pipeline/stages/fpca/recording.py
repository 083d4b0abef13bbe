"""``fpca.rrd``: the fpca stage's Rerun recording.

Series go through :mod:`pipeline.core.runs.rrlog`; series over normalised time use
the ``time`` timeline with one "second" per unit of normalised time (t_norm
in [0, 1]).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.core.motion.functional_pca import variance_summary
from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.runs.rrlog import APPLICATION_ID, log_scalar_series, recording, select_trials, trial_entity
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray


def log_fpca_recording(
    path: Path,
    tag: str,
    basis: FunctionalBasis,
    mean_traj: FloatArray,
    contribution: FloatArray,
    keys: list[TrialKey],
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
    root = f"fpca/{tag}"
    mean, std, cum = variance_summary(basis.explained_variance_ratio)
    blueprint = rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.BarChartView(origin=f"{root}/variance/mean", name="mean explained variance"),
                rrb.BarChartView(origin=f"{root}/variance/cumulative", name="cumulative"),
            ),
            rrb.Grid(*[rrb.TimeSeriesView(origin=f"{root}/contribution/q{j + 1}",
                                          name=f"DoF {j + 1} contribution (rad)") for j in range(7)]),
        )
    )
    with recording(path, APPLICATION_ID, blueprint) as rec:
        for j in range(7):
            rec.log(f"{root}/variance/q{j + 1}", rr.BarChart(basis.explained_variance_ratio[j]), static=True)
        rec.log(f"{root}/variance/mean", rr.BarChart(mean), static=True)
        rec.log(f"{root}/variance/sd", rr.BarChart(std), static=True)
        rec.log(f"{root}/variance/cumulative", rr.BarChart(cum), static=True)
        t = basis.t_norm
        s_max = basis.n_components
        names = [f"S{i + 1}" for i in range(s_max)]
        for j in range(7):
            log_scalar_series(rec, f"{root}/basis/q{j + 1}", t, np.column_stack([mean_traj[j], basis.mean_rad[j]]),
                              ["mean", "S0"])
            log_scalar_series(rec, f"{root}/basis/q{j + 1}", t, basis.components[j].T, names)
            log_scalar_series(rec, f"{root}/contribution/q{j + 1}", t, contribution[j].T, names)
        index = {k: i for i, k in enumerate(keys)}
        for k in select_trials(keys, mode, sample_size):
            log_scalar_series(rec, f"{root}/trials/{trial_entity(*k)}", t, curves[index[k]], JOINT_COLUMNS)
