"""The recorded path end to end: UE-ADL Vicon trials -> cluster marker model -> calibrate -> identify.

The identified elbow flexion is checked against the elbow angle that the
database's authors computed with their own model (shared/data/ue_adl
``*angles.csv``, trimmed to the movement and low-pass filtered): after the best
time lag, the two time courses must agree in shape.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.config.chest import ChestFrameConfig
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.artifacts.raw import STATIC_FILE, read_manifest, trials_from_table
from pipeline.core.io.files import read_table
from pipeline.core.markers.clusters import UE_ADL_RIGHT, cluster_model_from_static, static_pose
from pipeline.core.subjects.loading import load_subject, marker_model_for
from testkit.pipeline_helpers import REPO, data_overrides, run_stage

UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"
pytestmark = pytest.mark.skipif(not UE_ADL.exists(), reason="shared/data/ue_adl not present")
LETTER = {9: "F", 12: "D"}


def _best_lag_correlation(reference: np.ndarray, ours: np.ndarray) -> float:
    n = len(reference)
    return max(np.corrcoef(reference, ours[lag : lag + n])[0, 1] for lag in range(len(ours) - n + 1))


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory):
    """Participant 2's forward reaching and drinking, trials 1-2, through synth, calibrate and identify."""
    tmp_path = tmp_path_factory.mktemp("recorded")
    overrides = data_overrides(tmp_path, name="rec") + [
        "dataset=ue_adl", "dataset.name=rec", "dataset.subjects=[2]", "dataset.tasks=[9,12]", "dataset.reps=2",
        "rerun=off",
    ]
    for stage in ("synth", "calibrate", "identify"):
        _, ctx = run_stage(stage, overrides, tmp_path / f"run-{stage}")
    return ctx


def test_identified_elbow_follows_the_databases_elbow_angle(identified) -> None:
    ctx = identified
    calibration = pd.read_parquet(ctx.stage_dir("calibrate") / "calibration.parquet")
    assert len(calibration) == 1 and calibration.residual_rms_mm.iloc[0] < 12.0
    # The moving shoulder: the right acromion cluster's centre sits 10-23 mm from its static-trial place in the
    # trunk frame.
    manifest = read_manifest(ctx.raw_dir)
    model = marker_model_for(manifest, ctx.raw_dir, 2, 80.0)
    markers = load_subject(ctx.raw_dir, 2, [9, 12], model, ChestFrameConfig())
    assert markers.base_motion is not None and markers.base_motion.ok.all()
    assert 5.0 < np.median(np.linalg.norm(markers.base_motion.offset_mm, axis=1)) < 40.0
    joints = pq.read_table(ctx.stage_dir("identify") / "joints").to_pandas()
    assert len(joints.groupby(["task", "rep"])) == 4
    for (task, rep), trial in joints.groupby(["task", "rep"]):
        reference = pd.read_csv(UE_ADL / "ADL002" / f"ADL002{LETTER[task]}R{rep}angles.csv")
        elbow = reference["elbow flexion-extension"].to_numpy()
        ours = np.rad2deg(trial.sort_values("frame").q4.to_numpy())
        assert _best_lag_correlation(elbow, ours) > 0.98, (task, rep)
        assert abs(np.ptp(ours) - np.ptp(elbow)) < 0.2 * np.ptp(elbow), (task, rep)


def test_recorded_check_compares_every_identified_trial(identified, tmp_path: Path, capsys) -> None:
    """``python -m pipeline.recorded_check`` on the identify output.

    One row per trial and angle, aligned by the fingertip.
    """
    import json

    from pipeline.recorded_check.__main__ import main

    out = tmp_path / "check.json"
    assert main([str(identified.stage_dir("identify")), "--recorded-dir", str(UE_ADL), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| elbow_flexion | 9 forward reaching (UE-ADL F) | 2 |" in table
    result = json.loads(out.read_text())
    trials = pd.DataFrame(result["trials"])
    assert sorted(set(trials.trial)) == ["s02/t09/r1", "s02/t09/r2", "s02/t12/r1", "s02/t12/r2"]
    assert set(trials.aligned_by) == {"fingertip_speed"} and result["not_compared"] == []
    elbow = trials[trials.angle == "elbow_flexion"]
    assert (elbow.r > 0.98).all() and (elbow.range_ratio.between(0.7, 1.3)).all()
    assert (trials.lag_s.abs() <= 0.15 + 1e-9).all()  # within the searched window
    summary = {(r["angle"], r["task"]): r for r in result["summary"]}
    assert summary[("elbow_flexion", "all")]["n"] == 4
    # The database's shoulder angle is girdle-referenced: in the acromion cluster's frame the
    # humerus elevation follows it within a few degrees (1.6-2.9 deg on these trials when measured).
    girdle = trials[trials.angle == "humerus_elevation_girdle"]
    assert len(girdle) == 4 and (girdle.abs_r > 0.97).all() and (girdle.rmse_deg < 5.0).all()


def test_recorded_check_names_a_bad_source(tmp_path: Path, capsys) -> None:
    from pipeline.recorded_check.__main__ import main

    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path) in err


def test_static_pose_reproduces_the_landmark_frames(rng: np.random.Generator) -> None:
    """q_s recovers a chain pose from its own joint centres and axes."""
    q = np.array([0.4, -0.3, 0.5, 0.9, -0.6, 0.0, 0.0])
    pose = forward_kinematics(q, ArmGeometry(290.0, 250.0, 80.0, (150.0, -30.0, 40.0)))
    shoulder, elbow, wrist = pose.points_mm[0, :3]
    elbow_axis = pose.frames[0, 0][:, 2]  # z of the upper arm
    styloid_axis = pose.frames[0, 1][:, 2]  # z of the forearm
    np.testing.assert_allclose(static_pose(shoulder, elbow, wrist, elbow_axis, styloid_axis), q, atol=1e-12)


def test_cluster_model_reproduces_the_static_trial() -> None:
    from pipeline.stages.synth.formats import read_vicon_trajectories

    trial = read_vicon_trajectories(UE_ADL / "ADL001" / "ADL001_static.csv")
    static = {n: np.nanmean(trial.markers_mm[:, i], axis=0) for i, n in enumerate(trial.marker_names)}
    model = cluster_model_from_static(static)
    assert model.marker_names == UE_ADL_RIGHT.arm_markers and model.marker_set == "ue_adl_clusters"
    assert 200 < model.nominal_params[0] < 360 and 180 < model.nominal_params[1] < 300  # bone lengths, mm
    # At the static pose the nominal model puts every cluster marker where the static trial saw it.
    from pipeline.core.markers.clusters import trunk_frame

    R, o = trunk_frame(static, UE_ADL_RIGHT)
    seen = np.array([R.T @ (static[n] - o) for n in model.marker_names])

    def t(n):
        return R.T @ (static[n] - o)

    shoulder = t("RGTH") - np.array([25.0, 0.0, 0.0])
    q_s = static_pose(shoulder, 0.5 * (t("RLEP") + t("RMEP")), 0.5 * (t("RSPR") + t("RSPU")),
                      t("RLEP") - t("RMEP"), t("RSPR") - t("RSPU"))
    np.testing.assert_allclose(model.predict(q_s[None], model.nominal_params)[0], seen, atol=1e-9)


def test_the_ue_adl_set_has_a_moving_shoulder_that_follows_the_right_acromion_cluster() -> None:
    """conf/markerset/ue_adl.yaml turns it on; the model carries the cluster at its static place in the trunk frame."""
    from pipeline.core.markers.clusters import trunk_frame
    from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
    from pipeline.stages.synth.formats import read_vicon_trajectories

    trial = read_vicon_trajectories(UE_ADL / "ADL002" / "ADL002_static.csv")
    static = {n: np.nanmean(trial.markers_mm[:, i], axis=0) for i, n in enumerate(trial.marker_names)}
    mset = load_markerset(MARKERSET_DIR / "ue_adl.yaml")
    model = mset.marker_model(80.0, static)
    assert model.shoulder_cluster.names == ("RSHO1", "RSHO2", "RSHO3", "RSHO4")
    # Its static layout is where the trunk frame's own fit puts those markers: b_k = 0 at the static trial.
    rows = [model.reference_names.index(n) for n in model.shoulder_cluster.names]
    np.testing.assert_allclose(model.shoulder_cluster.layout_mm, model.reference_layout_mm[rows], atol=1e-12)
    R, o = trunk_frame(static, mset.cluster_set())
    np.testing.assert_allclose(model.shoulder_cluster.layout_mm[0], R.T @ (static["RSHO1"] - o), atol=1e-9)
    fixed = cluster_model_from_static(static, dataclasses.replace(mset.cluster_set(), moving_shoulder=False))
    assert fixed.shoulder_cluster is None
    np.testing.assert_array_equal(fixed.nominal_params, model.nominal_params)


def test_functional_joint_centres_fit_the_clusters_motion(identified) -> None:
    """The UE-ADL set's shoulder, elbow and wrist centres move from the landmarks to where the clusters turn about.

    The landmark elbow that the upper-arm and forearm clusters carry lies tens of mm
    apart between the two during the movements; the functional one far less.
    """
    from pipeline.core.subjects.loading import functional_centres, manifest_markerset

    ctx = identified
    manifest = read_manifest(ctx.raw_dir)
    mset = manifest_markerset(manifest, ctx.raw_dir / "manifest.json")
    assert mset.model.functional_joints
    model = marker_model_for(manifest, ctx.raw_dir, 2, 80.0)
    landmark = dataclasses.replace(mset, model=dataclasses.replace(mset.model, functional_joints=False))
    table = read_table(ctx.raw_dir / STATIC_FILE, filters=[("subject", "=", 2)], producer="synth")
    trial = trials_from_table(table, tuple(manifest["static_markers"]), where="static")[0]
    static_mm = {n: np.nanmean(trial.markers_mm[:, i], axis=0) for i, n in enumerate(trial.marker_names)}
    first = landmark.marker_model(80.0, static_mm)
    centres = functional_centres(ctx.raw_dir, 2, manifest["tasks"], first, mset, static_mm, ChestFrameConfig())
    # Mismatch kept (functional / landmark): the shoulder, with girdle and skin motion, least.
    for joint, kept in (("shoulder", 0.8), ("elbow", 0.5), ("wrist", 0.8)):
        c = centres[joint]
        assert c.n_frames > 500 and c.shift_mm < 60.0, joint
        assert c.mismatch_mm < kept * c.mismatch_prior_mm, (joint, c.mismatch_prior_mm, c.mismatch_mm)
    # The model identify uses carries them: its shoulder offset t is the functional shoulder.
    np.testing.assert_allclose(model.nominal_params[2:5], centres["shoulder"].point_mm, atol=1e-9)


def test_an_implausible_functional_centre_leaves_the_landmark(identified, monkeypatch, caplog) -> None:
    """A centre further from its landmark than MAX_FUNCTIONAL_SHIFT_MM is not used.

    The landmark model instead, and a warning.
    """
    import pipeline.core.subjects.loading as subject_markers

    ctx = identified
    manifest = read_manifest(ctx.raw_dir)
    mset = subject_markers.manifest_markerset(manifest, ctx.raw_dir / "manifest.json")
    table = read_table(ctx.raw_dir / STATIC_FILE, filters=[("subject", "=", 2)], producer="synth")
    trial = trials_from_table(table, tuple(manifest["static_markers"]), where="static")[0]
    static_mm = {n: np.nanmean(trial.markers_mm[:, i], axis=0) for i, n in enumerate(trial.marker_names)}
    monkeypatch.setattr(subject_markers, "MAX_FUNCTIONAL_SHIFT_MM", 1.0)
    with caplog.at_level("WARNING", logger="pipeline.core.subjects.loading"):
        model = marker_model_for(manifest, ctx.raw_dir, 2, 80.0)
    np.testing.assert_array_equal(model.nominal_params, mset.marker_model(80.0, static_mm).nominal_params)
    assert sum("is not used" in r.getMessage() for r in caplog.records) == 3
