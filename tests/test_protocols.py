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
import yaml

from pipeline.core.markers.markerset import MARKERSET_DIR
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, data_overrides, run_stage
from testkit.protocols import ISB_UPPER_LIMB, PLUGIN_GAIT_UPPER, SUBJECT_GEOMETRY, write_protocol_folder
from testkit.recordings import rewrite_folder

#: marker-set file -> its protocol's placements and the file names' prefix.
PROTOCOLS = {"isb_upper_limb": (ISB_UPPER_LIMB, "S"), "plugin_gait_upper": (PLUGIN_GAIT_UPPER, "P")}
TASKS = {"reach": 9, "drink": 12}
#: RMS error of each joint angle (q1-q7) over every identified frame, deg, per protocol. Mostly constant offsets:
#: each protocol's landmarks define the joints' zeros a little off the chain's (the styloids' axis, which sets
#: pronation's zero, is tilted about the forearm by the styloids' placement; Plug-in Gait's elbow axis comes from
#: the static arm's plane), and Plug-in Gait's single hand marker leaves the wrist's place along the forearm and
#: the hand's two angles weakly determined.
TOLERANCE_DEG = {
    "isb_upper_limb": (1.5, 2.0, 2.0, 1.5, 8.0, 4.5, 5.5),
    "plugin_gait_upper": (4.0, 2.0, 2.0, 2.5, 1.5, 10.0, 8.5),
}
#: The same errors' spread about their mean, deg: how well the angles are tracked once the zeros are set.
SPREAD_DEG = {
    "isb_upper_limb": (1.0, 1.5, 1.0, 1.0, 1.0, 2.0, 3.0),
    "plugin_gait_upper": (1.5, 2.0, 2.0, 1.0, 1.5, 9.0, 6.5),
}

def _stages(root: Path, markerset: str, lab: Path, name: str, *extra: str):
    """synth (the import), calibrate and identify of ``lab`` read with ``markerset``; the identify context."""
    overrides = data_overrides(root, name=name) + [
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
    return markerset, _stages(root, markerset, root / "lab", markerset), truth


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
    spread = np.nanstd(errors, axis=0)
    assert np.all(spread < SPREAD_DEG[markerset]), (markerset, np.round(spread, 2))


def test_calibration_finds_the_subjects_arm(identified) -> None:
    """Bone lengths and the shoulder centre (thorax frame) near the synthetic subject's.

    The forearm's length is where the wrist sits along it, which only the hand's markers show: Plug-in
    Gait's one hand marker trades it against the marker's place on the hand, so it is bounded loosely.
    """
    markerset, ctx, _ = identified
    calibration = pd.read_parquet(ctx.stage_dir("calibrate") / "calibration.parquet")
    assert len(calibration) == 1
    row = calibration.iloc[0]
    assert row.residual_rms_mm < 2.0, (markerset, row.residual_rms_mm)
    assert abs(row.l_ua_mm - SUBJECT_GEOMETRY.l_ua_mm) < 10.0, (markerset, row.l_ua_mm)
    forearm_mm = 10.0 if markerset == "isb_upper_limb" else 50.0
    assert abs(row.l_fa_mm - SUBJECT_GEOMETRY.l_fa_mm) < forearm_mm, (markerset, row.l_fa_mm)
    shoulder = np.array([row.t_x_mm, row.t_y_mm, row.t_z_mm])
    assert np.linalg.norm(shoulder - SUBJECT_GEOMETRY.shoulder_mm) < 12.0, (markerset, shoulder)


@pytest.mark.parametrize("identified", ["isb_upper_limb"], indirect=True)
def test_a_fixed_shoulder_fits_the_moving_girdle_worse(identified, tmp_path: Path) -> None:
    """The same ISB recordings with ``model.moving_shoulder: false``: the shoulder centre no longer follows RAC.

    The girdle's displacement then shows in the calibration residual and in the angles.
    """
    markerset, ctx, truth = identified
    doc = yaml.safe_load((MARKERSET_DIR / f"{markerset}.yaml").read_text())
    doc["model"]["moving_shoulder"] = False
    fixed_file = tmp_path / "fixed.yaml"
    fixed_file.write_text(yaml.safe_dump(doc))
    fixed = _stages(tmp_path, str(fixed_file), truth[0].path.parent, "fixed_shoulder")
    moving_rms = pd.read_parquet(ctx.stage_dir("calibrate") / "calibration.parquet").residual_rms_mm.iloc[0]
    fixed_rms = pd.read_parquet(fixed.stage_dir("calibrate") / "calibration.parquet").residual_rms_mm.iloc[0]
    assert fixed_rms > 2.0 * moving_rms, (moving_rms, fixed_rms)
    moving_err = np.sqrt(np.nanmean(_angle_errors_deg(ctx, truth) ** 2))
    fixed_err = np.sqrt(np.nanmean(_angle_errors_deg(fixed, truth) ** 2))
    assert fixed_err > moving_err, (moving_err, fixed_err)


def test_a_moving_shoulder_without_an_acromion_fails_at_start_up(tmp_path: Path) -> None:
    """The configuration error shows when the run starts (marker-set load), not as a subject rejected at calibrate."""
    lab = tmp_path / "lab"
    write_protocol_folder(lab, ISB_UPPER_LIMB, prefix="S", tasks={"reach": 9}, n_frames=20)
    doc = yaml.safe_load((MARKERSET_DIR / "isb_upper_limb.yaml").read_text())
    del doc["trunk"]["acromion"]
    bad = tmp_path / "no_acromion.yaml"
    bad.write_text(yaml.safe_dump(doc))
    overrides = data_overrides(tmp_path, name="lab") + [
        "dataset.source=recorded", f"dataset.markerset={bad}", f"dataset.recorded_dir={lab}",
        "dataset.subjects=[1]", "dataset.tasks=[9]", "dataset.reps=1",
    ]
    with pytest.raises(STARTUP_ERRORS, match=rf"^{bad}: model.moving_shoulder: true needs trunk.acromion"):
        check_start_up("synth", overrides)
    doc["model"]["moving_shoulder"] = False  # a shoulder fixed in the thorax: accepted
    bad.write_text(yaml.safe_dump(doc))
    check_start_up("synth", overrides)


def test_the_isb_set_without_an_upper_arm_cluster(tmp_path: Path) -> None:
    """``segments.upper_arm.markers: [RLE, RME]`` (the file's comment): the epicondyles alone track the humerus.

    Pronation's zero is then held only by the hand's markers, and calibration's forearm ``angle`` moves it
    further than with the cluster; the other angles stay as close.
    """
    placements = {k: v for k, v in ISB_UPPER_LIMB.items() if not k.startswith("RUA")}
    truth = write_protocol_folder(tmp_path / "lab", placements, prefix="S", tasks=TASKS)
    doc = yaml.safe_load((MARKERSET_DIR / "isb_upper_limb.yaml").read_text())
    doc["segments"]["upper_arm"]["markers"] = ["RLE", "RME"]
    landmarks_only = tmp_path / "landmarks_only.yaml"
    landmarks_only.write_text(yaml.safe_dump(doc))
    ctx = _stages(tmp_path, str(landmarks_only), tmp_path / "lab", "landmarks_only")
    errors = _angle_errors_deg(ctx, truth)
    rms, spread = np.sqrt(np.nanmean(errors**2, axis=0)), np.nanstd(errors, axis=0)
    assert np.all(rms < (2.0, 1.5, 2.0, 1.5, 16.0, 5.0, 7.0)), np.round(rms, 2)
    assert np.all(spread < (1.5, 1.5, 1.5, 1.0, 1.0, 5.0, 7.0)), np.round(spread, 2)


@pytest.mark.parametrize("identified", ["isb_upper_limb"], indirect=True)
def test_an_opensim_y_up_lab_gives_the_same_angles(identified, tmp_path: Path) -> None:
    """The ISB recordings turned into OpenSim's axes (x forward, y up, z right): read with ``lab: {up: +y}`` they give
    the Z-up lab's angles; read as Z-up they stop the import, naming the axis."""
    from pipeline.core.vocabulary.errors import DataError

    markerset, ctx, truth = identified
    y_up = rewrite_folder(truth[0].path.parent, tmp_path / "y_up", lab=("+y", "+x"))
    with pytest.raises(DataError, match=r"subject 1: the trunk in .*S01_static\.c3d points along the lab's \+y axis.*"
                                        r"set lab.up: '\+y' in .*isb_upper_limb\.yaml"):
        _stages(tmp_path / "as_z_up", markerset, y_up, "as_z_up")
    doc = yaml.safe_load((MARKERSET_DIR / f"{markerset}.yaml").read_text()) | {"lab": {"up": "+y"}}
    declared = tmp_path / "isb_y_up.yaml"
    declared.write_text(yaml.safe_dump(doc))
    theirs = _stages(tmp_path / "declared", str(declared), y_up, "y_up")
    columns = ["subject", "task", "rep", "frame", *JOINT_COLUMNS]
    a = pq.read_table(ctx.stage_dir("identify") / "joints").to_pandas()[columns].to_numpy()
    b = pq.read_table(theirs.stage_dir("identify") / "joints").to_pandas()[columns].to_numpy()
    np.testing.assert_array_equal(a[:, :4], b[:, :4])
    assert np.abs(a[:, 4:] - b[:, 4:]).max() <= 1e-9
