"""``calibrate.rrd``: measured vs predicted markers and the skeleton at each logged subject's calibration frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.core.runs import rrlog
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import key_label
from pipeline.stages.calibrate.subject import SubjectCalibration

#: Plot titles of the default blueprint (one unit each), to the series they show under each subject.
PANELS = {"joint angles (rad)": "joints", "marker residual RMS (mm)": "residual_mm"}


def write_recording(path: Path, outcomes: list[SubjectCalibration]) -> None:
    """The calibration frames laid one per second on the ``time`` timeline, under ``calibration/sNN``.

    The residual of each frame (mm) and the fitted joint angles (rad) are time
    series in their own panels; the time panel plays the first subject's frames.
    ``outcomes`` are calibrated subjects (``row`` set, so their frames, poses
    and model are too).
    """
    entities = [f"calibration/{key_label(out.subject)}" for out in outcomes]
    first = (0.0, float(len(outcomes[0].q_rad) - 1)) if outcomes and outcomes[0].q_rad is not None else None
    blueprint = rrlog.trial_blueprint("calibration", trials=entities, panels=PANELS, first_span_s=first)
    with rrlog.recording(path, rrlog.APPLICATION_ID, blueprint=blueprint) as rec:
        offset = 0.0
        for out, entity in zip(outcomes, entities, strict=True):
            row, model, q_rad, frames_mm = out.row, out.model, out.q_rad, out.frames_mm
            assert row is not None and model is not None and q_rad is not None and frames_mm is not None
            predicted, pose = model.predict_with_pose(q_rad, row.params)
            if out.base_offset_mm is not None:  # a moving shoulder translates the whole chain
                predicted = predicted + out.base_offset_mm[:, None, :]
                points = pose.points_mm + out.base_offset_mm[:, None, :]
            else:
                points = pose.points_mm
            residual = np.sqrt(np.nanmean(np.sum((frames_mm - predicted) ** 2, axis=-1), axis=1))
            t = np.arange(len(q_rad), dtype=np.float64)
            offset = rrlog.log_trial(
                rec, entity, offset, t,
                markers_mm={"arm": frames_mm, "predicted": predicted},
                skeleton_mm={"skeleton": points},
                series={"residual_mm": (residual[:, None], ["rms"]), "joints": (q_rad, list(JOINT_COLUMNS))},
            )
