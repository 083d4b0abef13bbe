"""``normalize.rrd``: the normalize stage's Rerun recording.

Series go through :mod:`pipeline.core.runs.rrlog` on the ``time`` timeline (s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from pipeline.core.runs.rrlog import APPLICATION_ID, log_scalar_series, recording, trial_entity
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.normalize.joint_trials import JointTrial


def _frame_times(trial: JointTrial) -> FloatArray:
    """The trial's sample times (n_frames,), s from 0."""
    return np.arange(trial.q_rad.shape[0], dtype=np.float64) * trial.dt_s


def log_normalize_recording(
    path: Path,
    raw: dict[TrialKey, JointTrial],
    keys: list[TrialKey],
    t_norm: FloatArray,
    curves: FloatArray,
    reference_duration_s: FloatArray,
    references: dict[str, JointTrial],
) -> None:
    """``normalize.rrd``: the logged trials before and after normalisation, and the references.

    Parameters
    ----------
    raw : dict of TrialKey to JointTrial
        The logged trials as cleaned (before normalisation).
    keys : list of TrialKey, length n
        The logged trials, in the order of ``curves``.
    t_norm : array, shape (n_samples,)
    curves : array, shape (n, n_samples, 7)
        Their normalised curves (rad).
    reference_duration_s : array, shape (n,)
        Duration of each one's reference (s).
    references : dict of str to JointTrial
        Group name -> reference trial.

    Notes
    -----
    Entities (under ``normalize/``): ``normalize/raw/<trial>/q*`` on the
    trial's own time (s), ``normalize/normalized/<trial>/q*`` on reference
    time (``t_norm * reference duration``, s), ``normalize/reference/<group>/q*``
    (the chosen reference trials).
    """
    views = []
    for k in keys:
        e = trial_entity(*k)
        views.append(rrb.TimeSeriesView(origin=f"normalize/raw/{e}", name=f"{e} raw (rad)"))
        views.append(rrb.TimeSeriesView(origin=f"normalize/normalized/{e}", name=f"{e} normalised (rad)"))
    blueprint = rrb.Blueprint(rrb.Grid(*views)) if views else None
    with recording(path, APPLICATION_ID, blueprint) as rec:
        for i, k in enumerate(keys):
            tr = raw[k]
            e = trial_entity(*k)
            t = _frame_times(tr)
            log_scalar_series(rec, f"normalize/raw/{e}", t, tr.q_rad, JOINT_COLUMNS)
            log_scalar_series(rec, f"normalize/normalized/{e}", t_norm * reference_duration_s[i], curves[i],
                              JOINT_COLUMNS)
        for group, tr in sorted(references.items()):
            t = _frame_times(tr)
            log_scalar_series(rec, f"normalize/reference/{group}", t, tr.q_rad, JOINT_COLUMNS)
