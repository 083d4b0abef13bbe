"""The identify stage on the tiny synthetic dataset: joints/, accuracy, bad input, Dask, recording."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_array_equal

from pipeline.config.identify import IdentifyConfig
from pipeline.core.artifacts.joints import JOINTS, JOINTS_DIR, TRIALS_FILE
from pipeline.core.artifacts.raw import read_truth_joints
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.io.files import read_table
from pipeline.core.markers.models import RigidSupportMarkerModel
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.runs.rrlog import recording_entities, stored_components
from pipeline.core.vocabulary.columns import FLAG_NO_MARKER, FLAG_SUPPORT_MISSING, JOINT_COLUMNS
from pipeline.core.vocabulary.errors import MissingInputError, StageFailed
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.identify.identification import identify_markers
from testkit.arm_synthetic import LIMITS, make_trial, subject_params
from testkit.identify_helpers import copy_calibration, copy_raw, damage, overrides_with
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, compose_config, run_stage

REJECTED_FILE = rejected_file("identify")

MODEL = RigidSupportMarkerModel()


def subject_with_elbow(seed: int, second_elbow_rad) -> tuple[RigidSupportMarkerModel, np.ndarray, SubjectMarkers]:
    """One subject's two trials in the chest frame (testkit.arm_synthetic): trial 1 with its elbow below 2.1 rad,
    trial 2 the same motion with the elbow ``second_elbow_rad(n)`` (rad, shape (n,)), markers with 0.5 mm noise."""
    rng = np.random.default_rng(seed)
    model = RigidSupportMarkerModel()
    params = subject_params(rng)
    first = make_trial(rng, model, params, (1, 1, 1), n_frames=200)
    while first.q_rad[:, 3].max() > 2.1:
        first = make_trial(rng, model, params, (1, 1, 1), n_frames=200)
    q = first.q_rad.copy()
    q[:, 3] = second_elbow_rad(len(q))
    second = model.predict(q, params) + rng.normal(0.0, 0.5, (len(q), model.n_markers, 3))
    y = np.concatenate([first.arm_chest_mm, second])
    n = len(q)
    subject = SubjectMarkers(1, [(1, 1, 1), (1, 2, 1)], [first.time_s, first.time_s], y, np.array([0, n, 2 * n]),
                             np.ones(2 * n, bool), np.zeros(2 * n, bool), np.zeros(2, int))
    return model, params, subject


@pytest.fixture(scope="module")
def model_subject():
    """Trial 1's elbow inside 2.2 rad, trial 2's beyond it throughout."""
    return subject_with_elbow(3, lambda n: 2.5 + 0.1 * np.sin(np.linspace(0, 3, n)))


@pytest.fixture(scope="module")
def identified(tiny_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("identify")
    overrides = overrides_with(tiny_dataset.overrides, processed=root / "processed")
    run_stage("calibrate", overrides + ["rerun=off"], root / "run-calibrate")
    _, ctx = run_stage("identify", overrides, root / "run")
    return ctx, overrides


def per_trial_rmse_deg(joints_dir, raw_dir) -> np.ndarray:
    est = pq.read_table(joints_dir).to_pandas()
    truth = read_truth_joints(raw_dir).to_pandas()
    merged = est.merge(truth, on=["subject", "task", "rep", "frame"], suffixes=("", "_true"))
    assert len(merged) == len(est)
    err = np.degrees(np.stack([merged[q] - merged[q + "_true"] for q in JOINT_COLUMNS], axis=1))
    groups = merged.groupby(["subject", "task", "rep"]).indices
    return np.array([np.sqrt(np.mean(err[i] ** 2, axis=0)) for i in groups.values()])


def test_joints_folder_reads_as_one_table(identified, tiny_dataset) -> None:
    ctx, _ = identified
    folder = ctx.stage_dir("identify") / JOINTS_DIR
    assert sorted(p.name for p in folder.iterdir()) == ["subject-01.parquet", "subject-02.parquet"]
    table = pq.read_table(folder)
    for name in JOINTS.names:
        assert table.schema.field(name).type == JOINTS.field(name).type
    truth = read_truth_joints(tiny_dataset.raw_dir)
    assert table.num_rows == truth.num_rows
    q = np.stack([table[c].to_numpy() for c in JOINT_COLUMNS], axis=1)
    assert np.all(np.isfinite(q))
    limits = np.asarray(compose_config([]).arm.joint_limits_rad)
    assert np.all(q >= limits[:, 0]) and np.all(q <= limits[:, 1])


def test_accuracy_against_the_truth(identified, tiny_dataset) -> None:
    ctx, _ = identified
    rmse = per_trial_rmse_deg(ctx.stage_dir("identify") / JOINTS_DIR, tiny_dataset.raw_dir)
    assert rmse.shape == (12, 7)
    assert np.all(np.median(rmse, axis=0) <= 1.0)
    assert np.all(np.percentile(rmse, 95, axis=0) <= 3.0)


def test_trial_table_reports_innovation_and_counts(identified) -> None:
    ctx, _ = identified
    trials = read_table(ctx.stage_dir("identify") / TRIALS_FILE).to_pandas()
    assert len(trials) == 12 and trials["accepted"].all()
    assert trials["residual_rms_mm"].between(0.3, 2.0).all()
    assert (trials["innovation_rms_mm"] >= trials["residual_rms_mm"]).all()
    assert (trials["n_missing"] > 0).any()  # the synthetic occlusion gaps are counted
    assert read_table(ctx.stage_dir("identify") / REJECTED_FILE).num_rows == 0


def test_recording_has_markers_skeleton_and_angles(identified) -> None:
    ctx, _ = identified
    entities = recording_entities(ctx.run_dir / "identify.rrd")
    for suffix in ("markers/arm", "markers/predicted", "skeleton", "joints/q1", "joints/q7", "innovation_mm/rms"):
        assert any(e.endswith(suffix) and "/s0" in e for e in entities), (suffix, sorted(entities))
    blueprint = stored_components(ctx.run_dir / "identify.rrd", "blueprint")
    queries = {v["ViewBlueprint:display_name"][0]: blueprint[f"{e}/ViewContents"]["ViewContents:query"]
               for e, v in blueprint.items() if "ViewBlueprint:display_name" in v}
    trials = sorted({e.rsplit("/joints/", 1)[0] for e in entities if "/joints/" in e})
    # Angles (rad) and the innovation (mm) in panels of their own, each showing every logged trial.
    assert queries["joint angles (rad)"] == [f"+ {t}/joints/**" for t in trials]
    assert queries["innovation RMS (mm)"] == [f"+ {t}/innovation_mm/**" for t in trials]
    selection = blueprint["/time_panel"]["TimePanelBlueprint:time_selection"][0]
    assert 0 <= selection["min"] < selection["max"] < 60e9  # the first trial, not the whole timeline


def test_bad_trials_are_flagged_or_rejected_and_the_rest_processed(identified, tiny_dataset, tmp_path) -> None:
    _, base = identified
    raw = copy_raw(tiny_dataset.raw_dir, tmp_path)
    hand = [n for n in MODEL.marker_names if n.startswith("hand")]
    damage(raw, [
        ((1, 6, 1), hand, slice(60, 140), None),  # the hand support gone for 0.8 s
        ((1, 12, 2), ["forearm_2"], slice(30, 70), np.array([45.0, -30.0, 20.0])),  # a ghost
        ((2, 1, 2), list(MODEL.marker_names), slice(20, None), None),  # the arm vanishes after 0.2 s
    ])
    overrides = overrides_with(base, raw=tmp_path / "raw", processed=tmp_path / "processed") + ["rerun=off"]
    run_stage("calibrate", overrides, tmp_path / "run-c")
    _, ctx = run_stage("identify", overrides, tmp_path / "run-i")
    rejected = read_table(ctx.stage_dir("identify") / REJECTED_FILE).to_pylist()
    assert [r["key"] for r in rejected] == ["s02/t01/r2"]
    assert "no usable marker" in rejected[0]["reason"]
    trials = read_table(ctx.stage_dir("identify") / TRIALS_FILE).to_pandas().set_index(["subject", "task", "rep"])
    assert not trials.loc[(2, 1, 2), "accepted"] and trials["accepted"].sum() == 11
    assert trials.loc[(1, 12, 2), "n_gated"] >= 40
    assert trials.loc[(1, 6, 1), "n_support_missing_frames"] >= 80
    joints = pq.read_table(ctx.stage_dir("identify") / JOINTS_DIR).to_pandas()
    assert not ((joints.subject == 2) & (joints.task == 1) & (joints.rep == 2)).any()
    gap = joints[(joints.subject == 1) & (joints.task == 6) & (joints.rep == 1) & joints.frame.between(60, 139)]
    assert (gap["quality_flags"] & FLAG_SUPPORT_MISSING).all() and np.isfinite(gap[list(JOINT_COLUMNS)]).all().all()
    assert ((joints["quality_flags"] & FLAG_NO_MARKER) == 0).eq(joints["ok"]).all()
    # accuracy of the damaged-but-kept trials stays within the goal
    rmse = per_trial_rmse_deg(ctx.stage_dir("identify") / JOINTS_DIR, tiny_dataset.raw_dir)
    assert np.all(np.percentile(rmse, 95, axis=0) <= 3.0)


def test_ghosts_are_gated_and_their_trial_kept_a_trial_that_fits_no_pose_rejected(
    identified, tiny_dataset, tmp_path
) -> None:
    """Rejection follows the achieved fit, not the share of gated samples."""
    _, base = identified
    raw = copy_raw(tiny_dataset.raw_dir, tmp_path)
    offset = np.array([40.0, 25.0, -30.0])
    damage(raw, [
        ((1, 1, 1), ["upper_arm_1", "forearm_1"], slice(None), offset),  # two ghosts for the whole trial
        # a third of them
        ((2, 6, 2), [n for n in MODEL.marker_names if n.endswith(("_1", "_2"))], slice(None), offset),
    ])
    overrides = overrides_with(base, raw=tmp_path / "raw", processed=tmp_path / "processed") + ["rerun=off"]
    run_stage("calibrate", overrides, tmp_path / "run-c")
    _, ctx = run_stage("identify", overrides, tmp_path / "run-i")
    rejected = {r["key"]: r["reason"] for r in read_table(ctx.stage_dir("identify") / REJECTED_FILE).to_pylist()}
    # two of 16 markers wrong: gated in every frame, the other 14 identify the trial, which is kept
    trials = read_table(ctx.stage_dir("identify") / TRIALS_FILE).to_pandas().set_index(["subject", "task", "rep"])
    assert trials.loc[(1, 1, 1), "accepted"]
    assert trials.loc[(1, 1, 1), "n_gated"] >= 0.9 * 2 * trials.loc[(1, 1, 1), "n_frames"]
    rmse = per_trial_rmse_deg(ctx.stage_dir("identify") / JOINTS_DIR, tiny_dataset.raw_dir)
    assert np.all(np.percentile(rmse, 95, axis=0) <= 3.0)
    # six of 16 moved together pull every update: no pose fits, and the residual says so
    assert sorted(rejected) == ["s02/t06/r2"]
    assert "marker residual RMS" in rejected["s02/t06/r2"] and "identify.max_residual_mm" in rejected["s02/t06/r2"]
    # camera-level noise keeps the gate at its floor; the trial that fits no pose raised its own
    assert (trials.drop(index=(2, 6, 2))["gate_mm"] == 15.0).all() and trials.loc[(2, 6, 2), "gate_mm"] > 15.0


def test_angles_pinned_on_a_joint_limit_are_rejected(model_subject) -> None:
    """Joint-angle plausibility: a trial whose elbow sits on the limit of D_q for most frames is rejected."""
    chain_model, params, subject = model_subject
    lower, upper = LIMITS[:, 0].copy(), LIMITS[:, 1].copy()
    upper[3] = 2.2  # trial 1 stays below; trial 2 flexes the elbow past it all the time
    out = identify_markers(1, chain_model, subject, params, IdentifyConfig(), (lower, upper), frozenset())
    reasons = dict(out.rejected)
    assert list(reasons) == [TrialKey(1, 2, 1)]
    assert ("joint limit of D_q" in reasons[TrialKey(1, 2, 1)]
            and "identify.max_clamped_fraction" in reasons[TrialKey(1, 2, 1)])
    assert "identify.clamped_residual_ratio" in reasons[TrialKey(1, 2, 1)]
    assert [q.accepted for q in out.quality] == [True, False]


def test_a_pose_on_a_joint_limit_that_fits_is_kept() -> None:
    """Pinned on a limit it barely passes, the chain still explains the markers: the trial stays.

    Trial 2 holds its elbow 0.001 rad past the limit in every frame, so every frame is
    pinned; its markers fit the pinned pose to the noise (0.5 mm), as well as trial 1,
    so it is kept; with a residual ratio below that fit it is rejected.
    """
    model, params, subject = subject_with_elbow(5, lambda n: np.full(n, 2.201))
    n = len(subject.markers_mm) // 2
    lower, upper = LIMITS[:, 0].copy(), LIMITS[:, 1].copy()
    upper[3] = 2.2
    kept = identify_markers(1, model, subject, params, IdentifyConfig(), (lower, upper), frozenset())
    assert kept.quality[1].n_clamped_frames > 0.9 * n
    assert [t.accepted for t in kept.quality] == [True, True]
    strict = identify_markers(1, model, subject, params, IdentifyConfig(clamped_residual_ratio=0.5),
                              (lower, upper), frozenset())
    assert [t.accepted for t in strict.quality] == [True, False]
    assert "identify.clamped_residual_ratio" in dict(strict.rejected)[TrialKey(1, 2, 1)]


def test_nothing_identified_fails_the_stage_and_keeps_old_outputs(identified, tmp_path) -> None:
    _, base = identified
    overrides = overrides_with(base, processed=tmp_path / "processed") + ["rerun=off"]
    run_stage("calibrate", overrides, tmp_path / "run-c")
    _, ictx = run_stage("identify", overrides, tmp_path / "run-i")
    before = pq.read_table(ictx.stage_dir("identify") / JOINTS_DIR)
    with pytest.raises(StageFailed, match="no trial"):
        run_stage("identify", overrides + ["identify.max_residual_mm=0.001"], tmp_path / "run-j")
    # The failed settings cache nothing; what they rejected is kept in the run's folder.
    rejected = read_table(tmp_path / "run-j" / REJECTED_FILE)
    assert rejected.num_rows == 12
    assert pq.read_table(ictx.stage_dir("identify") / JOINTS_DIR).equals(before)
    assert len([p for p in (tmp_path / "processed" / "tiny" / "identify").iterdir()
                if not p.is_symlink() and not p.name.startswith(".")]) == 1


def test_needs_the_calibration(tiny_dataset, tmp_path) -> None:
    overrides = overrides_with(tiny_dataset.overrides, processed=tmp_path / "processed") + ["rerun=off"]
    with pytest.raises(MissingInputError, match="calibrate"):
        run_stage("identify", overrides, tmp_path / "run")


def test_dask_cluster_gives_the_local_result(identified, tmp_path, caplog) -> None:
    import logging

    from distributed import LocalCluster

    caplog.set_level(logging.INFO, logger="pipeline.core.runs.parallel")
    ctx, base = identified
    with LocalCluster(host="127.0.0.1", protocol="tcp", n_workers=1, processes=False,
                      dashboard_address=":0") as cluster:
        overrides = overrides_with(base, processed=tmp_path / "processed")
        overrides += ["rerun=off", f"compute.scheduler_address={cluster.scheduler_address}"]
        copy_calibration(ctx, tmp_path / "processed" / "tiny")
        _, dctx = run_stage("identify", overrides, tmp_path / "run")
    assert f"running on the Dask cluster at {cluster.scheduler_address}" in caplog.text
    local = pq.read_table(ctx.stage_dir("identify") / JOINTS_DIR)
    remote = pq.read_table(dctx.stage_dir("identify") / JOINTS_DIR)
    assert remote.equals(local)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("identify.process_std_rad=[0.1]", "identify.process_std_rad"),
        ("identify.measurement_std_mm=0", "identify.measurement_std_mm"),
        ("identify.max_iterations=0", "identify.max_iterations"),
        ("identify.max_unobserved_fraction=2", "identify.max_unobserved_fraction"),
        ("identify.max_clamped_fraction=-0.1", "identify.max_clamped_fraction"),
        ("identify.clamped_residual_ratio=0", "identify.clamped_residual_ratio"),
        ("identify.gate_sigmas=-1", "identify.gate_sigmas"),
        ("identify.restart_ratio=0.5", "identify.restart_ratio"),
        ("identify.max_gated_fraction=0.2", "max_gated_fraction"),  # removed: rejection follows the achieved fit
    ],
)
def test_bad_options_fail_at_start_up(override: str, message: str) -> None:
    with pytest.raises(STARTUP_ERRORS, match=message):
        check_start_up("identify", [override])


def test_filter_only_option_runs_the_papers_forward_filter(identified, tmp_path) -> None:
    ctx, base = identified
    overrides = overrides_with(base, processed=tmp_path / "processed") + ["rerun=off", "identify.smoother=false"]
    copy_calibration(ctx, tmp_path / "processed" / "tiny")
    _, fctx = run_stage("identify", overrides, tmp_path / "run")
    smooth = pq.read_table(ctx.stage_dir("identify") / JOINTS_DIR)
    forward = pq.read_table(fctx.stage_dir("identify") / JOINTS_DIR)
    assert_array_equal(smooth["frame"].to_numpy(), forward["frame"].to_numpy())
    assert not np.array_equal(smooth["q1"].to_numpy(), forward["q1"].to_numpy())


def test_reruns_write_identical_files(identified, tmp_path) -> None:
    ctx, base = identified
    overrides = overrides_with(base, processed=tmp_path / "processed") + ["rerun=off"]
    copy_calibration(ctx, tmp_path / "processed" / "tiny")
    _, again = run_stage("identify", overrides, tmp_path / "run")
    for name in ("subject-01.parquet", "subject-02.parquet"):
        assert ((again.stage_dir("identify") / JOINTS_DIR / name).read_bytes()
                == (ctx.stage_dir("identify") / JOINTS_DIR / name).read_bytes())
    assert ((again.stage_dir("identify") / TRIALS_FILE).read_bytes()
            == (ctx.stage_dir("identify") / TRIALS_FILE).read_bytes())
