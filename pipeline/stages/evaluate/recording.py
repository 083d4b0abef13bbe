"""``evaluate.rrd``: the human arm and the generated arms side by side, with their joint curves.

Entities (mm, the arm's base frame, z up; ``time`` timeline in s from the segment's start):

* ``evaluate/<sNN/tNN/rN>/<method>/arm``: the arm (shoulder-elbow-wrist-hand
  line strip, forward kinematics with the subject's calibrated arm) along
  the human segment (``human``) and each method's motion (per-task grouping
  and the baselines), each arm shifted by ``SPACING_MM`` along x so they
  stand side by side, human first; ``.../<method>/hand_path`` the swept hand path;
* ``evaluate/<sNN/tNN/rN>/angles/<method>/q1..q7`` (rad).

Everything is under ``evaluate/``, so the run's other recordings (one
recording id per run) never share an entity with it.

Trials: ``rerun.sample_size`` of them, one per task as far as they go.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.config.evaluate import HUMAN
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.runs.rrlog import APPLICATION_ID, log_scalar_series, log_skeleton_series, recording, trial_entity
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.stages.evaluate.figures import motions_by_trial, shown_trials

SPACING_MM = 700.0
COLORS = {HUMAN: (30, 30, 30), "fpca_closed_form": (240, 150, 40), "fpca_map": (220, 50, 50),
          "min_jerk": (50, 110, 220), "linear": (150, 150, 150), "promp": (40, 170, 80)}


def write_recording(path: Path, motions: list, geometries: dict[int, ArmGeometry], sample_size: int) -> Path:
    """Write the recording of ``sample_size`` trials from the sampled ``motions``.

    ``motions`` are ``(method, basis, key, time_s, q)`` tuples (``q`` of shape
    (n, 7), rad); ``geometries`` maps a subject to its calibrated arm.
    """
    by_trial = motions_by_trial(motions)
    trials = shown_trials([k for k, ms in by_trial.items() if k[0] in geometries and any(x[0] == HUMAN for x in ms)],
                          sample_size)
    first = trial_entity(*trials[0]) if trials else ""
    views = rrb.Horizontal(rrb.Spatial3DView(origin="evaluate", name="human and generated arms"),
                           rrb.TimeSeriesView(origin=f"evaluate/{first}/angles", name="joint angles (rad)"),
                           column_shares=[3, 2])
    blueprint = rrb.Blueprint(views, collapse_panels=True)
    with recording(path, APPLICATION_ID, blueprint) as rec:
        for key in trials:
            geometry = geometries[key[0]]
            entity = trial_entity(*key)
            for i, (method, _, _, t, q) in enumerate(by_trial[key]):
                pts = forward_kinematics(q, geometry).points_mm + np.array([i * SPACING_MM, 0.0, 0.0])
                color = COLORS.get(method, (160, 90, 200))
                log_skeleton_series(rec, f"evaluate/{entity}/{method}/arm", t, pts, radius_mm=6.0, color=color)
                rec.log(f"evaluate/{entity}/{method}/hand_path",
                        rr.LineStrips3D([pts[:, 3]], radii=[2.0], colors=[color]), static=True)
                log_scalar_series(rec, f"evaluate/{entity}/angles/{method}", t, q, JOINT_COLUMNS)
    return path
