"""``identify.rrd``: the logged trials under ``identify/<trial>/``.

Per trial: measured and predicted markers, the skeleton, the joint angles and
the RMS innovation (mm).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.core.runs import rrlog
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.stages.identify.identification import LoggedTrial


def write_recording(path: Path, trials: list[LoggedTrial]) -> None:
    """The trials laid end to end on the ``time`` timeline, one entity per trial."""
    with rrlog.recording(path, rrlog.APPLICATION_ID, blueprint=rrlog.trial_blueprint("identify")) as rec:
        offset = 0.0
        for trial in sorted(trials, key=lambda t: t.key):
            offset = rrlog.log_trial(
                rec, rrlog.trial_entity(*trial.key, stage="identify"), offset, trial.time_s,
                markers_mm={"arm": trial.markers_mm, "predicted": trial.predicted_mm},
                skeleton_mm={"skeleton": trial.skeleton_mm},
                series={"joints": (trial.q_rad, JOINT_COLUMNS),
                        "innovation_mm": (trial.innovation_mm[:, None], ["rms"])},
            )
