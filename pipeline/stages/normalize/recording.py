"""``normalize.rrd``: the normalize stage's Rerun recording.

Series go through :mod:`pipeline.core.rrlog` on the ``time`` timeline (s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from pipeline.core.rrlog import APPLICATION_ID, log_scalar_series, recording, select_trials, trial_entity
from pipeline.core.schemas import JOINT_COLUMNS
from pipeline.stages.normalize.joint_trials import JointTrial
from pipeline.stages.normalize.time_warping import NormalizedTrials


def log_normalize_recording(path: Path, trials: list[JointTrial], result: NormalizedTrials, mode: str, sample_size: int) -> None:
    """``normalize.rrd``: sampled trials before and after normalisation, and the references.

    Entities (under ``normalize/``): ``normalize/raw/<trial>/q*`` on the trial's own time (s),
    ``normalize/normalized/<trial>/q*`` on reference time (``t_norm * reference
    duration``, s), ``normalize/reference/<group>/q*`` (the chosen reference trials).
    """
    chosen = select_trials(result.keys, mode, sample_size)
    by_key = {tr.key: tr for tr in trials}
    index = {k: i for i, k in enumerate(result.keys)}
    views = []
    for k in chosen:
        e = trial_entity(*k)
        views.append(rrb.TimeSeriesView(origin=f"normalize/raw/{e}", name=f"{e} raw"))
        views.append(rrb.TimeSeriesView(origin=f"normalize/normalized/{e}", name=f"{e} normalised"))
    blueprint = rrb.Blueprint(rrb.Grid(*views)) if views else None
    with recording(path, APPLICATION_ID, blueprint) as rec:
        for k in chosen:
            tr = by_key[k]
            e = trial_entity(*k)
            t = np.arange(tr.q_rad.shape[0]) * tr.dt_s
            log_scalar_series(rec, f"normalize/raw/{e}", t, tr.q_rad, JOINT_COLUMNS)
            i = index[k]
            log_scalar_series(rec, f"normalize/normalized/{e}", result.t_norm * result.reference_duration_s[i], result.curves[i], JOINT_COLUMNS)
        for group, k in sorted(result.references.items()):
            if k in by_key:
                tr = by_key[k]
                t = np.arange(tr.q_rad.shape[0]) * tr.dt_s
                log_scalar_series(rec, f"normalize/reference/{group}", t, tr.q_rad, JOINT_COLUMNS)
