"""``python -m pipeline.runs ui``: the MLflow UI on the project's store, bound to 127.0.0.1 (no server started)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from pipeline.core.vocabulary.errors import TrackingError
from pipeline.runs import ui as ui_module
from pipeline.runs.__main__ import main
from pipeline.runs.ui import serve_ui, ui_command


def test_the_command_serves_the_store_on_localhost_only() -> None:
    cmd = ui_command("sqlite:////p/outputs/mlflow.db", 5123)
    assert cmd[:4] == [sys.executable, "-m", "mlflow", "ui"]
    args = dict(zip(cmd[4::2], cmd[5::2], strict=True))
    assert args == {"--backend-store-uri": "sqlite:////p/outputs/mlflow.db", "--host": "127.0.0.1", "--port": "5123",
                    "--workers": "1"}


def test_ui_prints_the_url_and_runs_mlflow_on_the_default_store(tmp_path: Path, monkeypatch, capsys) -> None:
    (tmp_path / "outputs").mkdir()
    (tmp_path / "outputs" / "mlflow.db").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    ran: list[list[str]] = []
    monkeypatch.setattr(ui_module.subprocess, "call", lambda cmd: ran.append(cmd) or 0)  # no server is started
    assert main(["ui", "--port", "5077"]) == 0
    assert capsys.readouterr().out.startswith("MLflow UI on http://127.0.0.1:5077 ")
    (cmd,) = ran
    assert cmd == ui_command(f"sqlite:///{tmp_path.resolve()}/outputs/mlflow.db", 5077)


def test_the_printed_url_opens_the_experiment_on_its_runs_table(tmp_path: Path, capsys) -> None:
    import sqlite3

    store = tmp_path / "mlflow.db"
    with sqlite3.connect(store) as db:  # the one table the launcher reads, as MLflow's schema has it
        db.execute("CREATE TABLE experiments (experiment_id INTEGER PRIMARY KEY, name VARCHAR(256))")
        db.executemany("INSERT INTO experiments VALUES (?, ?)", [(0, "Default"), (4, "pipeline")])
    assert serve_ui(f"sqlite:///{store}", 5078, run=lambda cmd: 0) == 0
    assert "http://127.0.0.1:5078/#/experiments/4?workflowType=machine_learning " in capsys.readouterr().out
    assert serve_ui(f"sqlite:///{store}", 5078, run=lambda cmd: 0, experiment="other") == 0
    assert capsys.readouterr().out.startswith("MLflow UI on http://127.0.0.1:5078 ")  # no such experiment: the root


def test_no_store_or_a_bad_port_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["ui", "--uri", f"sqlite:///{tmp_path / 'none.db'}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no MLflow store at" in err
    with pytest.raises(TrackingError, match="--port 0"):
        serve_ui(f"sqlite:///{tmp_path / 'none.db'}", 0, run=lambda cmd: 0)
