"""``identify.rrd``: the logged trials under ``identify/<trial>/``.

Per trial (mm, z up; ``time`` timeline in s, the trials laid end to end, each
cleared when it ends): ``markers/arm`` and ``markers/predicted`` (measured
markers and the ones the identified model predicts), ``skeleton`` (shoulder,
elbow, wrist, hand), ``joints/q1..q7`` (rad) and ``innovation_mm/rms`` (RMS
innovation per frame, mm).

The default blueprint: the 3D view (``markers and skeleton (mm)``) framing
every logged trial, beside ``joint angles (rad)`` and ``innovation RMS (mm)``
(one panel per unit); the time panel plays the first trial with frames in a loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.core.runs import rrlog
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.stages.identify.identification import LoggedTrial

#: Plot titles of the default blueprint, to the series they show under each trial.
PANELS = {"joint angles (rad)": "joints", "innovation RMS (mm)": "innovation_mm"}


def write_recording(path: Path, trials: list[LoggedTrial]) -> None:
    """The trials laid end to end on the ``time`` timeline, one entity per trial."""
    shown = sorted((t for t in trials if len(t.time_s)), key=lambda t: t.key)
    entities = [rrlog.trial_entity(*t.key, stage="identify") for t in shown]
    scene = np.concatenate([np.concatenate([t.skeleton_mm, t.markers_mm], axis=1).reshape(-1, 3) for t in shown]
                           ) if shown else None
    first = (float(shown[0].time_s[0]), float(shown[0].time_s[-1])) if shown else None
    blueprint = rrlog.trial_blueprint("identify", trials=entities, panels=PANELS, first_span_s=first, scene_mm=scene)
    with rrlog.recording(path, rrlog.APPLICATION_ID, blueprint=blueprint) as rec:
        offset = 0.0
        for trial, entity in zip(shown, entities, strict=True):
            offset = rrlog.log_trial(
                rec, entity, offset, trial.time_s,
                markers_mm={"arm": trial.markers_mm, "predicted": trial.predicted_mm},
                skeleton_mm={"skeleton": trial.skeleton_mm},
                series={"joints": (trial.q_rad, JOINT_COLUMNS),
                        "innovation_mm": (trial.innovation_mm[:, None], ["rms"])},
            )
