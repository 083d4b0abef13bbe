"""Experiment tracking (pipeline.core.runs.tracking): metrics from stage outputs, a real SQLite MLflow store."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest

from pipeline.core.runs import rrlog
from pipeline.core.runs.mlflow_sidecar import open_client
from pipeline.core.runs.tracking import RunTracker, default_uri, record_metrics, stage_metrics
from pipeline.core.vocabulary.errors import TrackingError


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


def test_a_tracked_run_logs_params_metrics_tags_and_artifacts(tmp_path: Path) -> None:
    run = fake_run(tmp_path)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    tracker = RunTracker(_cfg(uri), run, ["+stage=all", "fpca.n_components=3"])
    rid = rrlog.set_run(rrlog.run_recording_id({"fpca": "key-fpca-3"}, {}))  # as the runner does before the first stage
    try:
        tracker.on_start(lambda name: None)("calibrate")
        tracker.close("FINISHED")
    finally:
        rrlog.set_run(None)
    client, exp_id = open_client(uri, "test")
    (r,) = client.search_runs([exp_id])
    assert r.info.status == "FINISHED" and r.info.run_name == run.name
    assert r.data.params["stage"] == "all" and r.data.params["fpca.n_components"] == "3"
    assert r.data.params["setting.seed"] == "0"
    assert r.data.metrics["calibrate.residual_rms_mm.max"] == pytest.approx(1.0)
    assert "calibrate.runtime_s" in r.data.metrics and "run.runtime_s" in r.data.metrics
    assert r.data.tags["output.fpca"] == "key-fpca-3" and r.data.tags["status.plan"] == "computed"
    assert r.data.tags["rerun.files"] == str(run / "identify.rrd")
    assert r.data.tags["rerun.recording_id"] == rid
    assert {a.path for a in client.list_artifacts(r.info.run_id)} >= {"report.md", "outputs.json", ".hydra"}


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


def test_a_list_of_stages_is_logged_whole(tmp_path: Path) -> None:
    from pipeline.config import compose_config

    tracker = RunTracker(compose_config(["+stage=[synth,calibrate]", "tracking.enabled=false"]), tmp_path, [])
    assert tracker.settings["stage.name"] == "synth,calibrate"
    assert (RunTracker(compose_config(["+stage=fpca", "tracking.enabled=false"]), tmp_path, [])
            .settings["stage.name"] == "fpca")
