"""Experiment tracking (pipeline.core.runs.tracking): metrics from stage outputs, a real SQLite MLflow store."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pandas as pd
import pytest

from pipeline.core.runs import rrlog
from pipeline.core.runs.mlflow_sidecar import end_stale_runs, open_client
from pipeline.core.runs.tracking import (
    RunTracker,
    default_uri,
    param_value,
    record_metrics,
    run_name,
    run_params,
    run_stages,
    stage_metrics,
)
from pipeline.core.vocabulary.errors import TrackingError
from testkit.faults import communicate_store_locked, lock_store


def fake_run(root: Path, name: str = "job", n_components: int = 3, residual: float = 0.8) -> Path:
    """A run folder whose outputs.json points at hand-made calibrate, identify, fpca and plan outputs."""
    out = root / "processed"
    folders = {s: out / s / f"key-{s}-{n_components}" for s in ("calibrate", "identify", "fpca", "plan")}
    for f in folders.values():
        f.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"subject": [1, 2], "residual_rms_mm": [residual, residual + 0.2], "n_outliers": [0, 3]}).to_parquet(
        folders["calibrate"] / "calibration.parquet")
    pd.DataFrame({"innovation_rms_mm": [2.0, 3.0, 4.0], "residual_rms_mm": [0.7, 0.8, 0.9], "n_gated": [1, 0, 2],
                  "accepted": [True, True, False]}).to_parquet(folders["identify"] / "identify_trials.parquet")
    pd.DataFrame({"key": ["s01/t01/r1"], "reason": ["x"]}).to_parquet(folders["identify"] / "identify_rejected.parquet")
    pd.DataFrame({"joint": [1] * n_components + [2] * n_components, "component": list(range(1, n_components + 1)) * 2,
                  "explained_variance_ratio": [0.8, 0.15, 0.05][:n_components] * 2}).to_parquet(
        folders["fpca"] / "variance.parquet")
    plan = folders["plan"] / "run" / "plan"
    plan.mkdir(parents=True)
    pd.DataFrame({"status": ["ok", "ok"], "success": [True, False], "M": [2, 3],
                  "min_distance_mm": [[60.0], [52.0]], "obstacles": [[[0, 0, 0, 50.0]], [[0, 0, 0, 50.0]]],
                  "runtime_s": [0.01, 0.03]}).to_parquet(plan / "results.parquet")
    run = root / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text(f"- +stage=all\n- fpca.n_components={n_components}\n")
    record = {s: {"key": f.name, "folder": str(f), "alias": "", "status": "computed"} for s, f in folders.items()}
    (run / "outputs.json").write_text(json.dumps(record))
    (run / "report.md").write_text("# report\n")
    (run / "identify.rrd").write_bytes(b"not a real recording")
    return run


def test_metrics_are_read_from_each_stage_output(tmp_path: Path) -> None:
    run = fake_run(tmp_path)
    m = record_metrics(json.loads((run / "outputs.json").read_text()))
    assert m["calibrate.residual_rms_mm.mean"] == pytest.approx(0.9) and m["calibrate.outliers"] == 3
    assert m["identify.innovation_rms_mm.median"] == 3.0 and m["identify.accepted"] == 2
    assert m["identify.rejected"] == 1
    assert (m["fpca.explained_variance.k1"] == pytest.approx(0.8)
            and m["fpca.explained_variance.k3"] == pytest.approx(1.0))
    assert m["plan.success_rate"] == 0.5 and m["plan.M.max"] == 3 and m["plan.clearance_mm.min"] == pytest.approx(2.0)
    assert stage_metrics("normalize", tmp_path / "absent") == {}


def _cfg(uri: str, required: bool = True) -> SimpleNamespace:
    tracking = SimpleNamespace(enabled=True, uri=uri, experiment="test", required=required)
    return SimpleNamespace(tracking=tracking, paths=SimpleNamespace(root="."), seed=0)


def _composed(uri: str, *overrides: str, required: bool = True, lock_timeout_s: float = 60.0) -> Any:
    from pipeline.config import compose_config

    return compose_config([*overrides, f"tracking.uri={uri}", "tracking.experiment=test",
                           f"tracking.required={str(required).lower()}", f"tracking.lock_timeout_s={lock_timeout_s}"])


def test_a_tracked_run_logs_params_metrics_tags_and_artifacts(tmp_path: Path) -> None:
    run = fake_run(tmp_path)
    (run / "plan").mkdir()
    (run / "plan" / "table.parquet").write_bytes(b"PAR1")  # a table and its manifest: both logged
    (run / "plan" / "table.parquet.manifest.json").write_text("{}")
    (run / "orphan.parquet.manifest.json").write_text("{}")  # a manifest without its file: not logged
    (run / "big.rrd").write_bytes(b"x" * 2_000_000)  # over tracking.artifact_max_mb: logged by reference
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    overrides = ["+stage=all", "fpca.n_components=3", f"tracking.uri={uri}"]
    cfg = _composed(uri, *overrides[:2], "tracking.artifact_max_mb=1")
    tracker = RunTracker(cfg, run, overrides)
    rid = rrlog.set_run(rrlog.run_recording_id({"fpca": "key-fpca-3"}, {}))  # as the runner does before the first stage
    try:
        tracker.on_start(lambda name: None)("calibrate")
        tracker.close("FINISHED")
    finally:
        rrlog.set_run(None)
    client, exp_id = open_client(uri, "test")
    assert client.get_experiment(exp_id).tags["mlflow.experimentKind"] == "custom_model_development"
    (r,) = client.search_runs([exp_id])
    assert r.info.status == "FINISHED" and r.info.run_name == "all fpca.n_components=3"
    assert r.data.params == tracker.params  # every setting of the run's stages, not only the overridden ones
    assert r.data.params["fpca.n_components"] == "3" and r.data.params["seed"] == "0"
    assert "stage" not in r.data.params and not any(k.startswith("setting.") for k in r.data.params)
    assert r.data.metrics["calibrate.residual_rms_mm.max"] == pytest.approx(1.0)
    assert "calibrate.stage_time_s" in r.data.metrics and "plan.scenario_time_s.mean" in r.data.metrics
    assert not any(k.endswith("runtime_s") or ".runtime_s." in k for k in r.data.metrics)
    duration_s = (r.info.end_time - r.info.start_time) / 1000
    assert duration_s == pytest.approx(r.data.metrics["run.wall_time_s"], abs=0.002)
    assert r.data.tags["output.fpca"] == "key-fpca-3" and r.data.tags["status.plan"] == "computed"
    assert r.data.tags["dataset"] == "synthetic" and r.data.tags["cached"] == "none"
    assert r.data.tags["stages"] == "synth,calibrate,identify,normalize,fpca,plan,evaluate"
    assert r.data.tags["pipeline.pid"] == str(os.getpid()) and "rerun.files" not in r.data.tags
    assert r.data.tags["rerun.recording_id"] == rid

    def listed(path: str = "") -> set[str]:
        found = set()
        for a in client.list_artifacts(r.info.run_id, path or None):
            found |= listed(a.path) if a.is_dir else {a.path}
        return found

    files = listed()
    assert {"report.md", "outputs.json", "identify.rrd", ".hydra/overrides.yaml", "plan/table.parquet",
            "plan/table.parquet.manifest.json", "big.rrd.ref.txt"} <= files
    assert "orphan.parquet.manifest.json" not in files and "big.rrd" not in files
    local = Path(client.download_artifacts(r.info.run_id, "big.rrd.ref.txt", str(tmp_path / "dl")))
    assert local.read_text().startswith(str((run / "big.rrd").resolve()))


def test_runs_with_different_overrides_log_the_same_param_keys() -> None:
    """Every setting of the run's stages is a param, so two sweep jobs differ in values only."""
    from pipeline.config import compose_config

    a = compose_config(["+stage=all", "tracking.enabled=false"])
    b = compose_config(["+stage=all", "fpca.n_components=5", "plan.smax=3", "tracking.enabled=false"])
    pa, pb = run_params(a, run_stages(a)), run_params(b, run_stages(b))
    assert pa.keys() == pb.keys() and len(pa) > 60
    assert {k for k in pa if pa[k] != pb[k]} == {"fpca.n_components", "plan.smax"}
    assert pb["fpca.n_components"] == "5" and pa["dataset.task_class"] == ""  # a null is empty, not "None"
    assert all("None" not in v for v in pa.values())
    assert run_name(b, ["+stage=all", "fpca.n_components=5", "plan.smax=3", "tracking.enabled=false",
                        "paths.root=/x"]) == "all fpca.n_components=5 plan.smax=3"
    fpca = compose_config(["+stage=[fpca,plan]", "tracking.enabled=false"])
    assert run_stages(fpca) == ["fpca", "plan"] and run_name(fpca, ["+stage=[fpca,plan]"]) == "fpca,plan"
    keys = run_params(fpca, run_stages(fpca)).keys()
    assert any(k.startswith("plan.") for k in keys) and not any(k.startswith("identify.") for k in keys)


def test_param_values_read_plainly() -> None:
    assert [param_value(v) for v in (None, True, 0.1 + 0.2, 1e-9, 100.0, [1.5, None], "x")] == [
        "", "true", "0.3", "1e-09", "100", "[1.5, null]", "x"]


def test_a_store_that_cannot_be_opened_is_one_line_unless_not_required(tmp_path: Path, caplog) -> None:
    (tmp_path / "a_file").write_text("")
    uri = f"sqlite:///{tmp_path / 'a_file' / 'mlflow.db'}"  # its folder is a file
    with pytest.raises(TrackingError, match=r"^tracking.uri=sqlite:.*cannot open the MLflow store") as info:
        RunTracker(_cfg(uri), tmp_path, []).open()
    assert "\n" not in str(info.value)
    tracker = RunTracker(_cfg(uri, required=False), tmp_path, [])
    tracker.open()
    assert not tracker.enabled and "goes on untracked" in caplog.text
    tracker.close()  # nothing to end


def test_default_store_is_under_outputs(tmp_path: Path) -> None:
    assert default_uri(tmp_path) == f"sqlite:///{tmp_path.resolve()}/outputs/mlflow.db"


def test_bad_tracking_values_fail_at_start_up() -> None:
    from pipeline.config import TrackingConfig
    from pipeline.core.vocabulary.errors import ConfigError

    with pytest.raises(ConfigError, match="tracking.experiment"):
        TrackingConfig(experiment=" ")
    with pytest.raises(ConfigError, match="tracking.uri"):
        TrackingConfig(uri="")


def test_answers_that_arrive_together_are_all_read() -> None:
    """Two JSON lines in the pipe at once (a slow run): the second answer is not lost behind the first."""
    import time

    from pipeline.core.runs.mlflow_sidecar import Sidecar

    sidecar = Sidecar.__new__(Sidecar)
    import queue
    import subprocess
    import sys
    import threading

    sidecar.proc = subprocess.Popen(
        [sys.executable, "-c", "print('{\"ok\": true}'); print('{\"ok\": true, \"run_id\": \"r\"}')"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    sidecar._answers = queue.Queue()
    threading.Thread(target=sidecar._read, daemon=True).start()
    time.sleep(0.5)  # both lines are in the pipe before the first is read
    assert sidecar.answer(5) == {"ok": True}
    assert sidecar.answer(5) == {"ok": True, "run_id": "r"}
    assert sidecar.answer(5)["ok"] is False  # the process ended


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_runs_left_running_by_ended_processes_are_marked_killed(tmp_path: Path) -> None:
    """Only a run whose owner (host, pid, process start) has ended is ended; a live or unknown owner is left alone."""
    from pipeline.core.runs.mlflow_sidecar import owner_tags

    client, exp_id = open_client(f"sqlite:///{tmp_path / 'mlflow.db'}", "test")
    mine = owner_tags()
    owners = {"dead": owner_tags(_dead_pid()) | {"pipeline.process_start": "1"}, "alive": mine,
              "reused pid": mine | {"pipeline.process_start": "1"}, "other host": mine | {"pipeline.host": "elsewhere"},
              "no owner": {}}
    ids = {name: client.create_run(exp_id, run_name=name, tags=tags).info.run_id for name, tags in owners.items()}
    assert sorted(end_stale_runs(client, exp_id)) == ["dead", "reused pid"]
    status = {name: client.get_run(i).info.status for name, i in ids.items()}
    assert status == {"dead": "KILLED", "alive": "RUNNING", "reused pid": "KILLED", "other host": "RUNNING",
                      "no owner": "RUNNING"}
    assert "had ended" in client.get_run(ids["dead"]).data.tags["pipeline.ended"]


def _started_tracker(tmp_path: Path, required: bool) -> tuple[RunTracker, Path]:
    run = fake_run(tmp_path)
    db = tmp_path / "mlflow.db"
    tracker = RunTracker(_composed(f"sqlite:///{db}", "+stage=all", required=required, lock_timeout_s=1.0), run, [])
    tracker.on_start(lambda name: None)("calibrate")
    assert tracker._started(raise_error=True)  # the helper has created the run before the store is locked
    return tracker, db


def test_a_store_locked_mid_run_fails_the_run_in_one_line(tmp_path: Path) -> None:
    tracker, db = _started_tracker(tmp_path, required=True)
    lock = lock_store(db)
    try:
        with pytest.raises(TrackingError) as info:
            tracker.close("FINISHED")
    finally:
        lock.rollback()
        lock.close()
    message = str(info.value)
    assert "\n" not in message and "[SQL" not in message and "INSERT" not in message
    assert message.startswith(f"tracking.uri=sqlite:///{db}: writing to the MLflow store failed after 4 attempts")
    assert "database is locked" in message and "not recorded: " in message and "metrics" in message
    client, exp_id = open_client(f"sqlite:///{db}", "test")
    (r,) = client.search_runs([exp_id])
    assert not r.data.metrics and r.info.status == "RUNNING"  # its end was not recorded either; a later run ends it


@pytest.mark.slow  # a second helper process importing MLflow, for the same lock as the test above
def test_a_store_locked_mid_run_is_a_warning_when_not_required(tmp_path: Path, caplog) -> None:
    tracker, db = _started_tracker(tmp_path, required=False)
    lock = lock_store(db)
    try:
        tracker.close("FINISHED")  # no error: the run exits 0
    finally:
        lock.rollback()
        lock.close()
    (warning,) = [r for r in caplog.records if r.levelname == "WARNING"]
    text = warning.getMessage()
    assert "not recorded: " in text and "metrics" in text and "tracking.required=false" in text
    assert "\n" not in text and "[SQL" not in text
    assert "finished" not in caplog.text.split(text)[-1]  # the run is not said to be recorded as finished


@pytest.mark.slow
def test_a_run_whose_store_is_locked_mid_run_exits_2_with_one_line(tmp_path: Path) -> None:
    """The real command line: the store is locked once the MLflow run exists, and stays locked to the end."""
    from testkit.pipeline_helpers import REPO, data_overrides

    db = tmp_path / "mlflow.db"
    overrides = [o for o in data_overrides(tmp_path) if not o.startswith("tracking.")]
    # Stages that outlast MLflow's import in the helper process, which creates the run (communicate_store_locked).
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "+stage=[synth,calibrate,identify]", *overrides,
                             "dataset.subjects=6", "dataset.reps=2", f"tracking.uri=sqlite:///{db}",
                             "tracking.lock_timeout_s=1", f"hydra.run.dir={tmp_path / 'run'}"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, locked = communicate_store_locked(proc, db)
    assert locked, out[-2000:]  # the run was created while the stages worked
    assert proc.returncode == 2, out[-2000:]
    errors = [line for line in out.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1 and "not recorded: " in errors[0] and f"tracking.uri=sqlite:///{db}" in errors[0]
    assert "[SQL" not in out and "MLflow run" not in out.split(errors[0])[-1]
