"""The calibrate stage on the tiny synthetic dataset: table, accuracy, rejections, recording, config errors."""

from __future__ import annotations

import logging
import re

import numpy as np
import pyarrow.compute as pc
import pytest
from numpy.testing import assert_array_equal

from pipeline.core.artifacts.calibration import CALIBRATION_FILE, RESIDUALS_SCHEMA, read_diagnoses
from pipeline.core.artifacts.raw import read_truth_subjects
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.io.files import read_table
from pipeline.core.markers.models import PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.runs.rrlog import recording_entities, stored_components
from pipeline.core.vocabulary.errors import StageFailed
from testkit.identify_helpers import copy_raw, damage, overrides_with, swap_labels
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, data_overrides, run_stage
from testkit.protocols import ISB_UPPER_LIMB, write_protocol_folder
from testkit.recordings import rewrite_recording

REJECTED_FILE = rejected_file("calibrate")


@pytest.fixture(scope="module")
def calibrated(tiny_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("calibrate")
    overrides = overrides_with(tiny_dataset.overrides, processed=root / "processed")
    _, ctx = run_stage("calibrate", overrides, root / "run")
    return ctx, overrides


def test_one_row_per_subject_close_to_the_truth(calibrated, tiny_dataset) -> None:
    ctx, _ = calibrated
    table = read_table(ctx.stage_dir("calibrate") / CALIBRATION_FILE)
    assert table["subject"].to_pylist() == [1, 2]
    for column in ("subject", *PARAM_NAMES, "residual_rms_mm", "n_frames_used"):
        assert column in table.column_names
    assert table["n_frames_used"].to_pylist() == [10, 10]
    assert max(table["residual_rms_mm"].to_pylist()) < 1.5
    truth = read_truth_subjects(tiny_dataset.raw_dir)
    est = np.stack([table[p].to_numpy() for p in PARAM_NAMES], axis=1)
    true = np.stack([truth[p].to_numpy() for p in PARAM_NAMES], axis=1)
    assert np.all(np.abs(est[:, :2] - true[:, :2]) < 2.0)  # bone lengths
    assert np.all(np.linalg.norm(est[:, 2:5] - true[:, 2:5], axis=1) < 5.0)  # shoulder offset
    assert read_table(ctx.stage_dir("calibrate") / REJECTED_FILE).num_rows == 0


def test_residuals_by_trial_and_marker_cover_the_calibration_frames(calibrated) -> None:
    ctx, _ = calibrated
    residuals, swaps = read_diagnoses(ctx.stage_dir("calibrate"))
    table = read_table(ctx.stage_dir("calibrate") / CALIBRATION_FILE)
    assert set(residuals.column_names) == set(RESIDUALS_SCHEMA.names)
    for subject, n_samples in zip(table["subject"].to_pylist(), table["n_residuals"].to_pylist(), strict=True):
        mine = residuals.filter(pc.equal(residuals["subject"], subject))
        assert sum(mine["n_samples"].to_pylist()) == n_samples  # every sample of the fit, once
        assert set(mine["marker"].to_pylist()) == set(RigidSupportMarkerModel().marker_names)
        assert all(mine["calibrated"].to_pylist())
    assert swaps.num_rows == 0  # clean synthetic data: no cluster disagrees with its layout


def test_a_label_swap_in_one_trial_is_found_and_named(tiny_dataset, tmp_path, caplog) -> None:
    raw = copy_raw(tiny_dataset.raw_dir, tmp_path)
    swap_labels(raw, (1, 6, 1), [("upper_arm_1", "upper_arm_6")])
    overrides = overrides_with(tiny_dataset.overrides, raw=tmp_path / "raw",
                               processed=tmp_path / "processed") + ["rerun=off"]
    with caplog.at_level(logging.WARNING, logger="pipeline.stages.calibrate.stage"):
        _, ctx = run_stage("calibrate", overrides, tmp_path / "run")
    _, swaps = read_diagnoses(ctx.stage_dir("calibrate"))
    [row] = swaps.to_pylist()
    assert (row["subject"], row["task"], row["rep"], row["cluster"]) == (1, 6, 1, "upper_arm")
    assert row["permutation"] == "upper_arm_1<->upper_arm_6"
    assert row["n_frames"] == row["n_frames_total"] and row["before_mm"] > 10.0 and row["after_mm"] < 1.0
    assert any("suspect label swap s01/t06/r1 upper_arm: labels upper_arm_1<->upper_arm_6" in m
               for m in caplog.messages), caplog.messages


def test_recording_shows_measured_and_predicted_markers(calibrated) -> None:
    ctx, _ = calibrated
    entities = recording_entities(ctx.run_dir / "calibrate.rrd")
    for suffix in ("markers/arm", "markers/predicted", "skeleton", "residual_mm/rms", "joints/q1"):
        assert any(e.endswith(f"calibration/s01/{suffix}") for e in entities), (suffix, sorted(entities))
    blueprint = stored_components(ctx.run_dir / "calibrate.rrd", "blueprint")
    queries = {v["ViewBlueprint:display_name"][0]: blueprint[f"{e}/ViewContents"]["ViewContents:query"]
               for e, v in blueprint.items() if "ViewBlueprint:display_name" in v}
    assert all(q.endswith("/joints/**") for q in queries["joint angles (rad)"])  # rad and mm apart
    assert all(q.endswith("/residual_mm/**") for q in queries["marker residual RMS (mm)"])
    assert "+ /calibration/s01/residual_mm/**" in queries["marker residual RMS (mm)"]


def test_same_seed_same_table(calibrated, tmp_path) -> None:
    ctx, overrides = calibrated
    _, again = run_stage("calibrate", overrides_with(overrides, processed=tmp_path / "p") + ["rerun=off"],
                         tmp_path / "run")
    a = read_table(ctx.stage_dir("calibrate") / CALIBRATION_FILE)
    b = read_table(again.stage_dir("calibrate") / CALIBRATION_FILE)
    for p in PARAM_NAMES:
        assert_array_equal(a[p].to_numpy(), b[p].to_numpy())


def test_a_subject_that_cannot_be_calibrated_is_rejected_and_the_rest_processed(tiny_dataset, tmp_path) -> None:
    raw = copy_raw(tiny_dataset.raw_dir, tmp_path)
    hand = [n for n in RigidSupportMarkerModel().marker_names if n.startswith("hand")]
    keys = [(2, t, r) for t in (1, 6, 12) for r in (1, 2)]
    damage(raw, [(k, hand, slice(None), None) for k in keys])  # subject 2 never shows the hand
    overrides = overrides_with(tiny_dataset.overrides, raw=tmp_path / "raw",
                               processed=tmp_path / "processed") + ["rerun=off"]
    _, ctx = run_stage("calibrate", overrides, tmp_path / "run")
    assert read_table(ctx.stage_dir("calibrate") / CALIBRATION_FILE)["subject"].to_pylist() == [1]
    rejected = read_table(ctx.stage_dir("calibrate") / REJECTED_FILE).to_pylist()
    assert [(r["key"], r["stage"]) for r in rejected] == [("s02", "calibrate")]
    # The rule and the measured value: how many frames show each support (subject 2's hand: none).
    n = re.fullmatch(r"calibration failed: no frame shows at least three markers of every support \(frames that "
                     r"show a support's: upper_arm (\d+), forearm (\d+), hand 0, of (\d+)\)", rejected[0]["reason"])
    assert n is not None and len(set(n.groups())) == 1, rejected[0]["reason"]


def test_nothing_calibrated_fails_the_stage(tiny_dataset, tmp_path) -> None:
    overrides = overrides_with(tiny_dataset.overrides, processed=tmp_path / "processed")
    overrides += ["rerun=off", "calibrate.max_residual_mm=0.01", "calibrate.n_restarts=0"]
    with pytest.raises(StageFailed, match="no subject"):
        run_stage("calibrate", overrides, tmp_path / "run")
    # Nothing is cached for a failed stage; what it rejected is kept in the run's folder.
    rejected = read_table(tmp_path / "run" / REJECTED_FILE).to_pylist()
    assert [r["key"] for r in rejected] == ["s01", "s02"]
    for r in rejected:  # the optimiser converged: the residual is what is above the limit, and by how much
        assert re.fullmatch(r"calibration rejected: residual RMS \d+\.\d\d mm above the limit 0\.01 mm "
                            r"\(calibrate\.max_residual_mm\)", r["reason"]), r["reason"]
        # The diagnoses: where the residual is highest, trial by trial and marker by marker.
        assert re.match(rf"worst trials {r['key']}/t\d\d/r\d \d+\.\d mm, .*; worst markers ", r["detail"]), r["detail"]
    assert not list((tmp_path / "processed" / "tiny").rglob(CALIBRATION_FILE))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("calibrate.loss=squares", "calibrate.loss"),
        ("calibrate.n_frames=1", "calibrate.n_frames"),
        ("calibrate.deviation_angle_rad=0", "calibrate.deviation_angle_rad"),
        ("chest.smooth_frames=4", "chest.smooth_frames"),
        ("calibrate.initial_params=[1,2,3]", "calibrate.initial_params"),
        ("calibrate.max_outlier_fraction=1.5", "calibrate.max_outlier_fraction"),
        ("calibrate.swap_tolerance_mm=0", "calibrate.swap_tolerance_mm"),
    ],
)
def test_bad_options_fail_at_start_up(override: str, message: str) -> None:

    with pytest.raises(STARTUP_ERRORS, match=message):
        check_start_up("calibrate", [override])


def test_four_labels_swapped_in_a_recorded_trial_are_found(tmp_path) -> None:
    """ISB recordings (C3D, a skin cluster measured in the static trial) with the upper-arm cluster relabelled in
    one of the subject's two trials: the swapped markers are outliers in half the calibration frames, so the
    subject is rejected for its outlier share, and the rejection names the trial, the markers and the swap."""
    swap = {"RUA1": "RUA3", "RUA3": "RUA1", "RUA2": "RUA4", "RUA4": "RUA2"}
    lab = tmp_path / "lab"
    write_protocol_folder(lab, ISB_UPPER_LIMB, prefix="S", tasks={"reach": 9, "drink": 12}, n_frames=200)
    rewrite_recording(lab / "S01_drink_1.c3d", relabel=swap)
    overrides = data_overrides(tmp_path, name="lab") + [
        "dataset.source=recorded", "dataset.markerset=isb_upper_limb", f"dataset.recorded_dir={lab}",
        "dataset.subjects=[1]", "dataset.tasks=[9,12]", "dataset.reps=1", "rerun=off",
    ]
    run_stage("synth", overrides, tmp_path / "run-synth")
    with pytest.raises(StageFailed, match="no subject"):
        run_stage("calibrate", overrides, tmp_path / "run-calibrate")
    [row] = read_table(tmp_path / "run-calibrate" / REJECTED_FILE).to_pylist()
    assert re.fullmatch(r"calibration rejected: outliers (\d+\.\d) % > 10 % \(calibrate\.max_outlier_fraction\): "
                        r"\d+ of 100 marker samples further than calibrate\.outlier_mm=15 mm from the fit",
                        row["reason"]), row["reason"]
    assert row["detail"].startswith("worst trials s01/t12/r1 ")
    assert re.search(r"suspect label swap s01/t12/r1 upper_arm: labels RUA1<->RUA3, RUA2<->RUA4 \(cluster distances "
                     r"off the static layout by \d+\.\d mm RMS, 0\.\d mm relabelled, in 200 of 200 frames\)",
                     row["detail"]), row["detail"]
