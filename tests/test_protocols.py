"""The shipped ISB and Plug-in Gait marker-set files on recordings generated in their protocols.

:mod:`testkit.protocols` places each protocol's markers at their anatomical
places on the synthetic thorax, shoulder girdle and arm, and writes C3D
trials and a static trial as a lab would hand them over. Through the stages
(synth import with the shipped file, calibrate, identify) the identified
joint angles must follow the synthetic truth. They cannot match it exactly:
the marker-set files' first estimates (the shoulder below the acromion, the
elbow from one epicondyle, the wrist bar's middle) are off by a few mm, and
the hand's static pose is taken as in line with the forearm; the tolerances
below bound what that leaves, and the shoulder girdle's displacement, which
a fixed shoulder would not follow, is tracked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from testkit.pipeline_helpers import data_overrides, run_stage
from testkit.protocols import ISB_UPPER_LIMB, PLUGIN_GAIT_UPPER, SUBJECT_GEOMETRY, write_protocol_folder

#: marker-set file -> its protocol's placements and the file names' prefix.
PROTOCOLS = {"isb_upper_limb": (ISB_UPPER_LIMB, "S"), "plugin_gait_upper": (PLUGIN_GAIT_UPPER, "P")}
TASKS = {"reach": 9, "drink": 12}
#: RMS error of each joint angle over every identified frame, deg (q1-q7), per protocol.
TOLERANCE_DEG = {
    "isb_upper_limb": (6.0, 4.0, 3.0, 3.0, 4.0, 4.0, 4.0),
    "plugin_gait_upper": (6.0, 4.0, 3.0, 3.0, 5.0, 6.0, 6.0),
}


def _stages(root: Path, markerset: str, lab: Path, *extra: str):
    overrides = data_overrides(root, name=markerset) + [
        "dataset.source=recorded", f"dataset.markerset={markerset}", f"dataset.recorded_dir={lab}",
        "dataset.subjects=[1]", "dataset.tasks=[9,12]", "dataset.reps=1", "rerun=off", *extra,
    ]
    ctx = None
    for stage in ("synth", "calibrate", "identify"):
        _, ctx = run_stage(stage, overrides, root / f"run-{stage}")
    return ctx


@pytest.fixture(scope="module", params=list(PROTOCOLS))
def identified(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """One subject, two trials of 4 s in the protocol, imported with the shipped file, calibrated and identified."""
    markerset = request.param
    root = tmp_path_factory.mktemp(markerset)
    placements, prefix = PROTOCOLS[markerset]
    truth = write_protocol_folder(root / "lab", placements, prefix=prefix, tasks=TASKS)
    return markerset, _stages(root, markerset, root / "lab"), truth


def _angle_errors_deg(ctx, truth) -> np.ndarray:
    """Identified minus true angle of every frame of every trial, deg, shape (n_frames, 7)."""
    joints = pq.read_table(ctx.stage_dir("identify") / "joints").to_pandas()
    errors = []
    for trial in truth:
        _, task, rep = trial.key
        ours = joints[(joints.task == task) & (joints.rep == rep)].sort_values("frame")
        frames = ours.frame.to_numpy()
        errors.append(np.rad2deg(ours[list(JOINT_COLUMNS)].to_numpy() - trial.q_rad[frames]))
    return np.concatenate(errors)


def test_identified_angles_follow_the_synthetic_truth(identified) -> None:
    markerset, ctx, truth = identified
    errors = _angle_errors_deg(ctx, truth)
    assert len(errors) > 0.9 * sum(len(t.q_rad) for t in truth)  # (almost) every frame identified
    rms = np.sqrt(np.nanmean(errors**2, axis=0))
    assert np.all(rms < TOLERANCE_DEG[markerset]), (markerset, np.round(rms, 2))


def test_calibration_finds_the_subjects_arm(identified) -> None:
    """Bone lengths and the shoulder centre (thorax frame) within a few mm of the synthetic subject's."""
    markerset, ctx, _ = identified
    calibration = pd.read_parquet(ctx.stage_dir("calibrate") / "calibration.parquet")
    assert len(calibration) == 1
    row = calibration.iloc[0]
    assert abs(row.l_ua_mm - SUBJECT_GEOMETRY.l_ua_mm) < 10.0, (markerset, row.l_ua_mm)
    assert abs(row.l_fa_mm - SUBJECT_GEOMETRY.l_fa_mm) < 10.0, (markerset, row.l_fa_mm)
    shoulder = np.array([row.t_x_mm, row.t_y_mm, row.t_z_mm])
    assert np.linalg.norm(shoulder - SUBJECT_GEOMETRY.shoulder_mm) < 12.0, (markerset, shoulder)
