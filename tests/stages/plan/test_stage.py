"""The plan stage end to end: outputs, sweep summary, bad input and config errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.core.artifacts.manifest import manifest_path
from pipeline.core.runs.rrlog import JOINT_COLORS, method_color, recording_entities, stored_components, unpack_rgb
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import ConfigError, StageFailed
from pipeline.stages.plan import summary
from testkit.pipeline_helpers import REPO, STARTUP_ERRORS, check_start_up, compose_config, data_overrides, run_stage


def _overrides(tmp: Path, basis_dir: Path, *extra: str) -> list[str]:
    return data_overrides(tmp) + [f"plan.basis={basis_dir}", *extra]


def _check_scenario_recording(folder: Path, scenario: str, touches: bool) -> None:
    """A scenario's recording says whether the obstacle touches the free path, with one colour per joint and variant."""
    from pipeline.stages.plan.recording import CLEARANCE_PANEL, SCENE_PANEL, STATEMENT_PANEL, angles_panel, speeds_panel

    path, root = folder / f"{scenario}.rrd", f"/plan/{scenario}"
    static = stored_components(path)
    statement = static[f"{root}/obstacle/statement"]["TextDocument:text"][0]
    said = "touches the free path**" if touches else "does not touch the free path**"
    assert said in statement and "minimum clearance of the free arm" in statement, statement
    (label,) = static[f"{root}/world/obstacles"]["Ellipsoids3D:labels"]
    assert label.endswith("touches the free path" if touches else "clear of it")
    assert recording_entities(path)[f"{root}/obstacle/clearance_free_mm/obstacle_1"] > 0
    for variant in ("penalty", "exact", "free"):
        arm = static[f"{root}/world/{variant}/arm"]
        assert unpack_rgb(arm["LineStrips3D:colors"][0]) == method_color(variant)
        assert arm["LineStrips3D:labels"] == [variant]
        for q in JOINT_COLUMNS:  # a joint has the same colour in the angle and the speed plots
            for kind in ("angles", "speeds"):
                assert unpack_rgb(static[f"{root}/{kind}/{variant}/{q}"]["SeriesLines:colors"][0]) == JOINT_COLORS[q]
    names = {v["ViewBlueprint:display_name"][0] for v in stored_components(path, "blueprint").values()
             if "ViewBlueprint:display_name" in v}
    assert names == {SCENE_PANEL, STATEMENT_PANEL, CLEARANCE_PANEL, angles_panel("penalty"), speeds_panel("penalty")}


def test_stage_writes_results_trajectories_report_and_recordings(tmp_path, basis_dir) -> None:
    _, ctx = run_stage("plan", _overrides(tmp_path, basis_dir, "plan.task=T4", "plan.obstacles=1"), tmp_path / "run")
    out = ctx.run_dir / "plan"
    res = pd.read_parquet(out / "results.parquet")
    assert len(res) == 4  # 2 placements x 2 variants
    for col in ("task", "n_obstacles", "placement", "variant", "M", "start_error_rad", "goal_error_rad", "obstacles",
                "min_distance_mm", "min_distance_free_mm", "cost_by_M", "runtime_s", "jerk_norm_rad", "sparc",
                "speed_peaks", "fallback_joints"):
        assert col in res.columns
    onp = res[res.placement == "on_free_path"]
    assert (onp.status == "ok").all() and onp.cleared.all() and onp.free_hits.all()
    for _, r in onp.iterrows():
        radii = np.array([o[3] for o in r.obstacles])
        assert np.all(np.asarray(r.min_distance_mm) > radii) and np.all(np.asarray(r.min_distance_free_mm) < radii)
        assert max(r.start_error_rad, r.goal_error_rad) < 1e-3 and r.M >= 2
    paper = res[res.placement == "paper"]
    assert np.allclose([o[:3] for o in paper.obstacles.iloc[0]], [[-35, 202, 310]])  # Table 2 as given
    traj = pd.read_parquet(out / "trajectories.parquet")
    assert set(traj.variant) == {"free", "penalty", "exact"}
    assert {"q1", "q7", "hand_x_mm", "elbow_z_mm", "time_s", "sample"} <= set(traj.columns)
    assert (res.time_warp == "linear").all()  # a point-to-point basis keeps the paper's model
    report = (out / "report.md").read_text()
    assert "Table 3" in report and "Table 4" in report and "(2)" in report  # the paper's M beside ours
    assert list(out.glob("fig10_*.png")) and list(out.glob("fig11_*.png"))
    ent = recording_entities(out / "rerun" / "T4_obs1_on_free_path.rrd")
    for e in ("/world/obstacles", "/world/exact/arm", "/world/penalty/hand_path", "/angles/exact/q4",
              "/speeds/free/q1"):
        assert f"/plan/T4_obs1_on_free_path{e}" in ent, sorted(ent)
    _check_scenario_recording(out / "rerun", "T4_obs1_on_free_path", touches=True)
    _check_scenario_recording(out / "rerun", "T4_obs1_paper", touches=bool(paper.free_hits.iloc[0]))
    # The sweep summary gathers job folders.
    job2 = tmp_path / "sweep" / "job2" / "plan"
    job2.mkdir(parents=True)
    for name in ("results.parquet", "trajectories.parquet"):
        for f in (out / name, manifest_path(out / name)):  # a job's artifact: the table and its manifest
            (job2 / f.name).write_bytes(f.read_bytes())
    (tmp_path / "sweep" / "job1").symlink_to(ctx.run_dir)
    assert summary.main([str(tmp_path / "sweep"), "--scenarios", str(REPO / "conf/plan/paper.yaml"),
                         "--no-figures"]) == 0
    gathered = pd.read_parquet(tmp_path / "sweep" / "plan_summary" / "results.parquet")
    assert len(gathered) == 4


def test_rest_to_rest_basis_is_planned_over_its_reach_window_and_arrives_at_rest(tmp_path) -> None:
    from pipeline.core.artifacts.fpca import write_basis
    from tests.core.motion.test_trajectory import _reach_hold_return_basis

    folder = tmp_path / "basis"
    write_basis(_reach_hold_return_basis(), folder)
    _, ctx = run_stage("plan", _overrides(tmp_path, folder, "plan.task=T1", "plan.obstacles=0", "plan.figures=false"),
                       tmp_path / "run")
    res = pd.read_parquet(ctx.run_dir / "plan" / "results.parquet")
    assert (res.status == "ok").all() and (res.time_warp == "minjerk").all()
    a, b = res.basis_window.iloc[0]
    assert 0.1 < a < 0.25 and 0.36 <= b < 0.42  # after the idle phase, to the end of the reach
    assert res.start_speed_rad_s.max() < 1e-9 and res.end_speed_rad_s.max() < 1e-9
    assert res.goal_error_rad.max() < 1e-9


def test_bad_scenarios_give_failed_rows_and_the_rest_still_runs(tmp_path, basis_dir) -> None:
    data = yaml.safe_load((REPO / "conf/plan/paper.yaml").read_text())
    data["tasks"]["T1"]["q0"][6] = 1.4  # dof 7 range is [-0.7, 1.0]
    from pipeline.core.arm.chain import forward_kinematics
    from testkit.planner import GEOMETRY

    wrist = forward_kinematics(np.array(data["tasks"]["T2"]["q_fin"]), GEOMETRY).points_mm[0, 2]
    data["obstacles"]["T2"]["1"] = [[*wrist.tolist(), 30.0]]  # contains the goal arm
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    # The rows are written, then the stage fails, summing up what could not be planned.
    with pytest.raises(StageFailed, match=r"plan: 2 of 4 scenario row\(s\) could not be planned: 1 x start pose "
                                          r"outside the joint ranges: q7=1.400.*; 1 x obstacle 1 .*goal pose"):
        run_stage("plan", _overrides(tmp_path, basis_dir, f"plan.scenarios_file={path}", "plan.task=all",
                                     "plan.obstacles=1", "plan.placement=paper", "plan.variant=exact",
                                     "rerun.enabled=false", "plan.figures=false"), tmp_path / "run")
    res = pd.read_parquet(tmp_path / "run" / "plan" / "results.parquet").set_index("task")
    assert (res.loc["T1", "status"] == "failed"
            and "start pose outside the joint ranges: q7=1.400" in res.loc["T1", "message"])
    assert res.loc["T2", "status"] == "failed" and "contains the arm at the goal pose" in res.loc["T2", "message"]
    assert (res.loc[["T3", "T4"], "status"] == "ok").all()


def test_an_edited_scenario_file_gives_another_plan_key(tmp_path, basis_dir) -> None:
    """plan.scenarios_file is a path: the key holds the file's content.

    So a cached plan of the old tables is not reused.
    """
    from pipeline import runner
    from pipeline.config import resolve_config
    from pipeline.core.runs.context import RunContext

    path = tmp_path / "scenarios.yaml"
    text = (REPO / "conf/plan/paper.yaml").read_text()
    path.write_text(text)
    cfg = resolve_config(compose_config(["+stage=plan",
                                         *_overrides(tmp_path, basis_dir, f"plan.scenarios_file={path}")]))
    ctx = RunContext.from_config(cfg, tmp_path / "run")
    before = runner.stage_outputs(cfg, ctx, ["plan"])["plan"]
    assert before.description["settings"]["scenarios_sha256"] is not None
    assert runner.stage_outputs(cfg, ctx, ["plan"])["plan"].key == before.key
    data = yaml.safe_load(text)
    data["tasks"]["T1"]["q0"][0] += 0.01
    path.write_text(yaml.safe_dump(data))
    assert runner.stage_outputs(cfg, ctx, ["plan"])["plan"].key != before.key


def test_too_small_basis_fails_the_obstacle_rows_only(tmp_path, basis) -> None:
    from pipeline.core.artifacts.fpca import FunctionalBasis, write_basis

    small = FunctionalBasis(basis.t_norm, basis.mean_rad, basis.components[:, :2],
                            basis.explained_variance_ratio[:, :2])
    write_basis(small, tmp_path / "small")
    # A basis named by hand (plan.basis) is only read when planning: the stage fails once the rows are written.
    with pytest.raises(StageFailed, match=r"plan: 2 of 3 scenario row\(s\) could not be planned: 2 x the basis has "
                                          r"2 components, fewer than plan.smax = 3"):
        run_stage("plan", _overrides(tmp_path, tmp_path / "small", "plan.task=T3", "plan.placement=on_free_path",
                                     "plan.variant=exact", "plan.smax=3", "rerun.enabled=false",
                                     "plan.figures=false"), tmp_path / "run")
    res = pd.read_parquet(tmp_path / "run" / "plan" / "results.parquet").set_index("n_obstacles")
    assert res.loc[0, "status"] == "ok"
    for n in (1, 2):
        assert res.loc[n, "status"] == "failed"
        assert "2 components, fewer than plan.smax = 3" in res.loc[n, "message"]


@pytest.mark.parametrize(("override", "match"), [
    ("plan.task=T9", "plan.task='T9'"),
    ("plan.obstacles=3", "plan.obstacles='3'"),
    ("plan.potential=cubic", "plan.potential"),
    ("plan.placement=random", "plan.placement"),
    ("plan.time_warp=cubic", "plan.time_warp"),
    ("plan.basis_window=start", "plan.basis_window"),
])
def test_bad_options_fail_at_start_up(tmp_path, basis_dir, override, match) -> None:
    with pytest.raises(STARTUP_ERRORS, match=match):
        check_start_up("plan", _overrides(tmp_path, basis_dir, override))


def test_same_config_gives_identical_trajectories(tmp_path, basis_dir) -> None:
    extra = ("plan.task=T2", "plan.obstacles=2", "plan.placement=on_free_path", "rerun.enabled=false",
             "plan.figures=false")
    outs = []
    for name in ("a", "b"):
        _, ctx = run_stage("plan", _overrides(tmp_path, basis_dir, *extra), tmp_path / name)
        outs.append(ctx.run_dir / "plan")
    assert (outs[0] / "trajectories.parquet").read_bytes() == (outs[1] / "trajectories.parquet").read_bytes()
    a, b = (pd.read_parquet(o / "results.parquet").drop(columns=["runtime_s", "runtime_global_s"]) for o in outs)
    pd.testing.assert_frame_equal(a, b)


def test_global_search_runs_on_failure_only(tmp_path, basis_dir) -> None:
    """`on_failure` (the default) leaves a solved scenario alone and searches after a failed local solve."""
    base = ("plan.task=T4", "plan.obstacles=1", "plan.placement=on_free_path", "plan.variant=exact", "rerun=off",
            "plan.figures=false")
    _, ctx = run_stage("plan", _overrides(tmp_path, basis_dir, *base), tmp_path / "ok")
    solved = pd.read_parquet(ctx.run_dir / "plan" / "results.parquet").iloc[0]
    assert solved.status == "ok" and np.isnan(solved.cost_global)
    starved = (*base, "plan.max_iter=1", "plan.smax=2")
    _, ctx = run_stage("plan", _overrides(tmp_path, basis_dir, *starved, "plan.global_search=none"), tmp_path / "none")
    local = pd.read_parquet(ctx.run_dir / "plan" / "results.parquet").iloc[0]
    _, ctx = run_stage("plan", _overrides(tmp_path, basis_dir, *starved), tmp_path / "fail")
    searched = pd.read_parquet(ctx.run_dir / "plan" / "results.parquet").iloc[0]
    assert local.status == "failed" and np.isnan(local.cost_global) and np.isfinite(searched.cost_global)
    assert searched.cost_global <= local.cost_by_M[-1]


def test_a_basis_named_by_hand_is_checked_at_start_up(tmp_path) -> None:
    with pytest.raises(ConfigError, match="plan.basis: no basis.parquet"):
        run_stage("all", data_overrides(tmp_path) + [f"plan.basis={tmp_path / 'nowhere'}"], tmp_path / "run")
    assert not (tmp_path / "raw").exists()  # nothing ran


def test_a_basis_smaller_than_smax_is_refused_at_start_up(tmp_path) -> None:
    """fpca.n_components below plan.smax would fail every obstacle scenario: refused before any stage runs,
    naming both keys; with no obstacle scenario selected the combination is harmless and accepted."""
    with pytest.raises(ConfigError, match=r"plan.smax=4 exceeds fpca.n_components=3"):
        check_start_up("all", data_overrides(tmp_path) + ["fpca.n_components=3", "plan.smax=4"])
    check_start_up("all", data_overrides(tmp_path) + ["fpca.n_components=3", "plan.smax=4", "plan.obstacles=0"])
    check_start_up("all", data_overrides(tmp_path) + ["fpca.n_components=4", "plan.smax=4"])
