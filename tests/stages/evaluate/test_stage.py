"""The evaluate stage end to end on hand-made joint angles: outputs, the protocol's honesty, bad input."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from pipeline.config import resolve_config
from pipeline.config.evaluate import LEARNED, REFERENCES
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.artifacts.calibration import write_calibration
from pipeline.core.artifacts.manifest import manifest_path
from pipeline.core.markers.models import PARAM_NAMES
from pipeline.core.runs.rrlog import FRAMING_FOV_DEG, method_color, recording_entities, stored_components, unpack_rgb
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.folds import Fold
from pipeline.stages.evaluate.protocol import ModelSettings, evaluate_fold, plan_folds, segment_features, training_group
from testkit.human_segments import human_segments
from testkit.joint_curves import compose_config, make_dataset, write_joints_folder
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, context_for, run_as, write_stage_output

SUBJECTS, TASKS, REPS = 4, (1, 12, 22), 2
#: Per subject: l_ua, l_fa, shoulder offset (mm); the support parameters do not matter here.
ARMS = {s: (290.0 + 5 * s, 250.0 + 3 * s, (170.0, -60.0 + s, 110.0)) for s in range(1, SUBJECTS + 1)}


def _overrides(tmp_path, *extra):
    return ["+stage=evaluate", "dataset.name=ev", f"paths.raw={tmp_path / 'raw'}",
            f"paths.processed={tmp_path / 'processed'}", "compute.n_jobs=1", "compute.progress=false",
            "tracking.enabled=false", f"dataset.subjects=[{','.join(str(s) for s in range(1, SUBJECTS + 1))}]",
            f"dataset.tasks=[{','.join(str(t) for t in TASKS)}]", "evaluate.folds=2", "evaluate.min_group_trials=4",
            "evaluate.n_components=3", "evaluate.figure_trials=2", "rerun.sample_size=2", *extra]


def _calibration_rows():
    rows = []
    for s, (l_ua, l_fa, t) in ARMS.items():
        params = np.zeros(len(PARAM_NAMES))
        params[:5] = [l_ua, l_fa, *t]
        rows.append(SimpleNamespace(subject=s, params=params, at_bounds=[], residual_rms_mm=1.0, n_frames_used=10,
                                    n_residuals=100, n_outliers=0, nfev=5, status="ok"))
    return rows


def _with_flags(table: pa.Table) -> pa.Table:
    """The identify stage's columns beyond the angles: every frame measured."""
    n = table.num_rows
    return (table.append_column("n_markers", pa.array(np.full(n, 16, np.int8)))
            .append_column("quality_flags", pa.array(np.zeros(n, np.uint8)))
            .append_column("ok", pa.array(np.ones(n, bool))))


def _run(tmp_path, *extra, name="run"):
    cfg = resolve_config(compose_config(_overrides(tmp_path, *extra)))
    ctx = context_for(cfg, tmp_path / name)
    table = _with_flags(make_dataset(seed=3, subjects=SUBJECTS, tasks=TASKS, reps=REPS, noise_rad=2e-4))
    write_joints_folder(table, ctx)
    write_stage_output(ctx, "calibrate", lambda folder: write_calibration(_calibration_rows(), folder))
    ctx = run_as(cfg, ctx, "evaluate", force=True)
    return cfg, ctx, table


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evaluate")
    cfg, ctx, table = _run(tmp)
    out = ctx.run_dir / "evaluate"
    return SimpleNamespace(cfg=cfg, ctx=ctx, table=table, out=out, results=pd.read_parquet(out / "results.parquet"),
                           traj=pd.read_parquet(out / "trajectories.parquet"), tmp=tmp)


def test_outputs_hold_every_trial_method_and_grouping(evaluated) -> None:
    res, out = evaluated.results, evaluated.out
    n_trials = SUBJECTS * len(TASKS) * REPS
    assert res[res.method == "human"].shape[0] == n_trials
    # human + the learned methods x 2 groupings + min_jerk + linear + the two human floors (REPS = 2: every
    # trial has another repetition)
    assert len(res) == n_trials * (1 + len(LEARNED) * 2 + 2 + len(REFERENCES))
    assert set(res[res.reference].method) == set(REFERENCES) and not res[res.reference].closest.any()
    assert (res.status == "ok").all(), res[res.status != "ok"].message.tolist()
    for name in ("results.parquet", "trajectories.parquet"):
        assert manifest_path(out / name).exists()
    assert (out / "report.md").exists() and (out / "evaluate_trials.png").exists()
    report = (out / "report.md").read_text()
    assert "## Per method" in report and "fpca_map (per_task)" in report and "minimum-jerk sub-movements" in report
    # REPS = 2: one other repetition each, so personal_k [1, 2, 4] is capped to [1], and the report says so.
    assert "- evaluate.personal_k [1, 2, 4]: no person has more than 1 other repetition(s) of a task here, so " \
        "k=2, k=4 became k=1: k = [1]" in report
    assert set(res[res.method == "fpca_map_personal"].personal_k) == {1}
    entities = recording_entities(evaluated.ctx.run_dir / "evaluate.rrd")
    assert any(e.endswith("/human/arm") for e in entities) and any(e.endswith("/fpca_map/arm") for e in entities)
    # Exactly one closest method per trial.
    closest = res[res.closest].groupby(["subject", "task", "rep"]).size()
    assert len(closest) == n_trials and (closest == 1).all()


def _arm_points(path) -> np.ndarray:
    """Every point of every arm strip logged in a recording, shape (n, 3), mm."""
    from rerun.chunk import RrdReader

    points = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path.endswith("/arm") and not chunk.is_static:
            batch = chunk.to_record_batch()
            if "LineStrips3D:strips" in batch.schema.names:
                for row in batch.column("LineStrips3D:strips").to_pylist():
                    points += [p for strip in row or [] for p in strip]
    return np.asarray(points, dtype=float)


def test_recording_names_each_method_in_one_colour_and_frames_every_arm(evaluated) -> None:
    from pipeline.stages.evaluate.recording import LEGEND_ENTITY, LEGEND_PANEL, SCENE_PANEL, joint_panel

    path = evaluated.ctx.run_dir / "evaluate.rrd"
    entities, static = recording_entities(path), stored_components(path)
    trials = sorted({e.rsplit("/", 2)[0] for e in entities if e.endswith("/human/arm")})
    methods = sorted({e.split("/")[-2] for e in entities if e.endswith("/arm")})
    assert trials and {"human", "fpca_map", "min_jerk", "linear"} <= set(methods)
    legend = static[f"/{LEGEND_ENTITY}"]["TextDocument:text"][0]
    for trial in trials:
        for method in methods:
            color = method_color(method)
            arm = static[f"{trial}/{method}/arm"]
            assert arm["LineStrips3D:labels"] == [method] and unpack_rgb(arm["LineStrips3D:colors"][0]) == color
            for q in JOINT_COLUMNS:  # the same colour in the 3D view and every joint's plot
                series = static[f"{trial}/joints/{q}/{method}"]
                assert series["SeriesLines:names"] == [method]
                assert unpack_rgb(series["SeriesLines:colors"][0]) == color
            assert f"| {method} | #{color[0]:02x}{color[1]:02x}{color[2]:02x} |" in legend
    blueprint = stored_components(path, "blueprint")
    names = {v["ViewBlueprint:display_name"][0] for v in blueprint.values() if "ViewBlueprint:display_name" in v}
    assert names == {SCENE_PANEL, LEGEND_PANEL, *(joint_panel(q) for q in JOINT_COLUMNS)}
    (eye,) = [v for e, v in blueprint.items() if e.endswith("/EyeControls3D")]
    position, target = np.array(eye["EyeControls3D:position"][0]), np.array(eye["EyeControls3D:look_target"][0])
    points = _arm_points(path)
    axis = (target - position) / np.linalg.norm(target - position)
    cos = (points - position) @ axis / np.linalg.norm(points - position, axis=1)
    assert len(points) and (cos >= np.cos(np.radians(FRAMING_FOV_DEG) / 2)).all()  # the camera sees every arm


def test_segments_are_the_first_move_with_their_bounds(evaluated) -> None:
    human = evaluated.results[evaluated.results.method == "human"]
    table = evaluated.table.to_pandas()
    for _, r in human.iterrows():
        trial = table[(table.subject == r.subject) & (table.task == r.task) & (table.rep == r.rep)]
        assert 0 < r.segment_start_frame < r.segment_end_frame < trial.frame.max()
        assert r.duration_s == pytest.approx((r.segment_end_frame - r.segment_start_frame) / 100.0)
        assert r.segment_end_rule in ("hold", "dip")


def test_metrics_recomputed_from_the_trajectories(evaluated) -> None:
    res, traj = evaluated.results, evaluated.traj
    q_cols = list(JOINT_COLUMNS)
    for (s, t, r), g in traj.groupby(["subject", "task", "rep"]):
        human = g[g.method == "human"]
        qh = human[q_cols].to_numpy()
        time_s = human.time_s.to_numpy()
        l_ua, l_fa, sh = ARMS[s]
        hand_h = forward_kinematics(qh, ArmGeometry(l_ua, l_fa, 80.0, sh)).hand_mm
        for (method, basis), m in g.groupby(["method", "basis"]):
            q = m[q_cols].to_numpy()
            np.testing.assert_array_equal(m.time_s.to_numpy(), time_s)  # sampled at the human's own times
            row = res[(res.subject == s) & (res.task == t) & (res.rep == r) & (res.method == method)
                      & (res.basis == basis)]
            assert len(row) == 1
            row = row.iloc[0]
            assert row.joint_rmse_deg == pytest.approx(np.degrees(np.sqrt(np.mean((q - qh) ** 2))),
                                                       rel=1e-12, abs=1e-12)
            per_joint = np.degrees(np.sqrt(np.mean((q - qh) ** 2, axis=0)))
            np.testing.assert_allclose(row[[f"joint_rmse_{c}_deg" for c in q_cols]].to_numpy(float), per_joint,
                                       rtol=1e-12, atol=1e-12)
            hand = forward_kinematics(q, ArmGeometry(l_ua, l_fa, 80.0, sh)).hand_mm
            assert row.hand_rmse_mm == pytest.approx(np.sqrt(np.mean(np.sum((hand - hand_h) ** 2, axis=1))),
                                                     rel=1e-9, abs=1e-9)
            assert row.goal_error_rad == pytest.approx(np.abs(q[-1] - qh[-1]).max(), abs=1e-15)
            if method != "human":
                v, vh = (np.linalg.norm(np.gradient(x, time_s, axis=0), axis=1) for x in (q, qh))
                assert row.speed_correlation == pytest.approx(np.corrcoef(v, vh)[0, 1], abs=1e-9)
            if method not in ("promp", "dmp", "human"):  # exact for these (floors: the blend meets both ends)
                assert max(row.start_error_rad, row.goal_error_rad) < 1e-9
            elif method == "promp":  # within its observation noise
                assert max(row.start_error_rad, row.goal_error_rad) < 1e-3
            elif method == "dmp":  # starts exactly, converges to its goal
                assert row.start_error_rad < 1e-12 and row.goal_error_rad < 1e-2


def test_same_settings_give_identical_results(evaluated, tmp_path) -> None:
    _, ctx, _ = _run(evaluated.tmp, name="again")
    again = pd.read_parquet(ctx.run_dir / "evaluate" / "results.parquet")
    pd.testing.assert_frame_equal(again, evaluated.results)


_segments = human_segments


def test_no_subject_is_on_both_sides_of_a_fold() -> None:
    segs = _segments(range(1, 6))
    for n in (0, 2, 3):
        for fold in plan_folds(segs, n):
            train = {segs[i].key.subject for i in fold.train}
            test = {segs[i].key.subject for i in fold.test}
            assert train and test and not train & test
    assert len(plan_folds(segs, 9)) == 5  # more folds than subjects: leave one out
    cfg = resolve_config(compose_config(["+stage=evaluate"]))
    settings = ModelSettings.from_config(cfg.evaluate, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, 0)
    crossed = Fold(train=np.arange(0, 6), test=np.arange(3, 9), test_subjects=(2, 3))  # subject 2 on both sides
    with pytest.raises(ValueError, match="both sides"):
        evaluate_fold(0, crossed, segs, segment_features(segs, settings), {}, ("global",), settings, 2)


def test_training_groups_fall_back_from_task_to_class_to_all() -> None:
    keys = [TrialKey(1, 12, r) for r in range(1, 4)] + [TrialKey(1, 15, r) for r in range(1, 3)] + [TrialKey(1, 1, 1)]
    assert training_group(12, "per_task", keys, 3).label == "task 12"
    assert training_group(15, "per_task", keys, 3).label == "class transitive"  # 5 transitive trials
    assert training_group(1, "per_task", keys, 3).label == "all tasks"  # one intransitive trial
    assert training_group(12, "global", keys, 3).label == "all tasks"


@pytest.mark.parametrize("override, match", [
    ("evaluate.methods=[fpca_map,foo]", "unknown method"),
    ("evaluate.folds=1", "evaluate.folds"),
    ("dataset.subjects=[1]", "at least two subjects"),
    ("evaluate.n_components=100", "evaluate.n_components"),
    ("evaluate.personal_shrinkage=1.5", "evaluate.personal_shrinkage must be null"),
    ("evaluate.personal_between_scale=-1", "evaluate.personal_between_scale must be a finite number"),
    ("evaluate.segments.onset_frac=0", "onset_frac"),
])
def test_bad_options_fail_at_start_up(tmp_path, override, match) -> None:
    with pytest.raises(STARTUP_ERRORS, match=match):
        check_start_up("evaluate", _overrides(tmp_path, override)[1:])


def test_a_training_side_too_small_fails_the_learned_rows_only() -> None:
    segs = _segments([1], reps=1) + _segments([2], reps=2, seed=1)  # one training segment of subject 1
    cfg = resolve_config(compose_config(["+stage=evaluate"]))
    settings = ModelSettings.from_config(cfg.evaluate, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, 0)
    fold = Fold(train=np.array([0]), test=np.array([1, 2]), test_subjects=(2,))
    rows = evaluate_fold(0, fold, segs, segment_features(segs, settings), {}, ("per_task",), settings, 2).rows
    by_method = {r["method"]: r for r in rows if r["subject"] == 2 and r["rep"] == 1}
    for name in LEARNED:
        if name == "dmp":  # one demonstration is enough to imitate
            assert by_method[name]["status"] == "ok"
            continue
        assert by_method[name]["status"] == "failed" and re.search("at least (2|two)", by_method[name]["message"])
        assert np.isnan(by_method[name]["joint_rmse_deg"])
    assert by_method["min_jerk"]["status"] == "ok" and by_method["linear"]["status"] == "ok"
    assert by_method["min_jerk"]["closest"] or by_method["linear"]["closest"] or by_method["dmp"]["closest"]


def test_the_recorded_default_is_nine_participants_left_out_one_at_a_time_with_its_choices_recorded() -> None:
    cfg = resolve_config(compose_config(["dataset=ue_adl", "+stage=evaluate"]))
    assert list(cfg.dataset.subjects) == list(range(1, 10)) and cfg.evaluate.folds == 0
    assert cfg.evaluate.selection_note and cfg.evaluate.selection
    for record in cfg.evaluate.selection:  # each recorded choice is the value the config runs with
        head, _, tail = record.setting.removeprefix("evaluate.").partition(".")
        value = getattr(getattr(cfg.evaluate, head), tail) if tail else getattr(cfg.evaluate, head)
        chosen = None if record.chosen.startswith("null") else record.chosen
        assert str(value) == str(chosen) or (chosen is None and value is None), record.setting
        assert chosen is None or record.chosen in record.candidates, record.setting
