"""``python -m pipeline.runs compare``: jobs side by side from a sweep folder or an MLflow experiment."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.runs.__main__ import main
from testkit.pipeline_helpers import REPO, data_overrides, run_cli
from tests.core.runs.test_tracking import fake_run


def test_a_sweep_folder_gives_one_row_per_job(tmp_path: Path, capsys) -> None:
    sweep = tmp_path / "multirun" / "2026-01-01" / "10-00-00-1"
    for n in (2, 3):
        fake_run(tmp_path, f"multirun/2026-01-01/10-00-00-1/fpca.n_components={n}", n_components=n, residual=0.1 * n)
    assert main(["compare", str(sweep), "--json", str(tmp_path / "rows.json")]) == 0
    table = capsys.readouterr().out
    assert "common overrides: `stage=all`" in table
    header = table.splitlines()[2]
    assert header.startswith("| job | fpca.n_components | calibrate.") and "plan.success_rate" in header
    assert "| fpca.n_components=2 | 2 | " in table
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert [r["overrides"]["fpca.n_components"] for r in rows] == ["2", "3"]
    assert rows[1]["outputs"]["fpca"] == "key-fpca-3"
    assert rows[0]["metrics"]["calibrate.residual_rms_mm.mean"] == pytest.approx(0.3)
    assert rows[0]["metrics"]["fpca.explained_variance.k2"] == pytest.approx(0.95)


def test_an_unknown_run_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["compare", str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["compare", "no-such-experiment", "--uri", f"sqlite:///{tmp_path / 'none.db'}"]) == 2
    err = capsys.readouterr().err
    assert "unknown run 'no-such-experiment'" in err and err.count("\n") == 1
    (tmp_path / "empty").mkdir()
    assert main(["compare", str(tmp_path / "empty")]) == 2
    assert "no run in this folder" in capsys.readouterr().err


@pytest.mark.slow
def test_a_tracked_multirun_sweep_is_compared_from_folder_and_from_mlflow(tmp_path: Path, basis_dir: Path) -> None:
    """A real ``-m`` plan sweep (joblib launcher), tracked in a tmp SQLite store, then compared both ways."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    overrides = [o for o in data_overrides(tmp_path) if not o.startswith("tracking.")]
    result = run_cli(["-m", "+stage=plan", *overrides, f"plan.basis={basis_dir}", "plan.task=T1,T4", "plan.obstacles=0",
                      "plan.figures=false", f"tracking.uri={uri}", "tracking.experiment=sweep",
                      f"hydra.sweep.dir={tmp_path / 'sweep'}"])
    assert result.returncode == 0, result.stderr[-2000:]
    rows = []
    for target in (str(tmp_path / "sweep"), "sweep"):
        out = subprocess.run([sys.executable, "-m", "pipeline.runs", "compare", target, "--uri", uri, "--json",
                              str(tmp_path / "rows.json")], cwd=REPO, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert "| job | plan.task |" in out.stdout
        rows.append(sorted(json.loads((tmp_path / "rows.json").read_text()), key=lambda r: r["overrides"]["plan.task"]))
    from_folder, from_mlflow = rows
    assert [r["overrides"]["plan.task"] for r in from_mlflow] == ["T1", "T4"]
    for a, b in zip(from_folder, from_mlflow, strict=True):
        assert a["overrides"] == b["overrides"] and a["outputs"] == b["outputs"] and set(a["outputs"]) == {"plan"}
        assert b["metrics"]["plan.success_rate"] == a["metrics"]["plan.success_rate"]
        assert "plan.stage_time_s" in b["metrics"] and "plan.scenario_time_s.mean" in b["metrics"]


def test_verify_reads_the_default_folders_and_exits_1_on_a_damaged_output(tmp_path: Path, monkeypatch, capsys) -> None:
    from pipeline.core.runs.store import StageOutput

    monkeypatch.chdir(tmp_path)  # data/raw and data/processed, the configured defaults, are under it
    out = StageOutput(tmp_path / "data" / "processed" / "tiny", "fpca", "aaaaaaaaaaaa", {})
    with out.writing() as tmp:
        (tmp / "basis.bin").write_bytes(b"b" * 64)
    assert main(["verify"]) == 0
    assert "1 output(s) checked" in capsys.readouterr().out
    (out.folder / "basis.bin").write_bytes(b"c" * 64)
    assert main(["verify"]) == 1
    printed = capsys.readouterr().out
    assert f"DAMAGED {Path('data/processed/tiny/fpca/aaaaaaaaaaaa')}" in printed and "basis.bin: checksum" in printed
    assert main(["verify", str(tmp_path / "nowhere")]) == 2


def test_gc_lists_then_removes_an_output_nothing_refers_to(tmp_path: Path, monkeypatch, capsys) -> None:
    from pipeline.core.runs.store import StageOutput, point_alias

    monkeypatch.chdir(tmp_path)
    outputs = [StageOutput(tmp_path / "data" / "processed" / "tiny", "fpca", key, {}) for key in ("a" * 12, "b" * 12)]
    for out in outputs:
        with out.writing() as tmp:
            (tmp / "basis.bin").write_bytes(b"b" * 2048)
    point_alias(outputs[1], "all")
    assert main(["gc"]) == 0
    listed = capsys.readouterr().out
    assert "unreferenced output" in listed and "a" * 12 in listed and "b" * 12 not in listed and "--yes" in listed
    assert main(["gc", "--yes"]) == 0
    assert "removed 1 item(s), freed 2.1 KiB" in capsys.readouterr().out  # basis.bin and output.json
    assert not outputs[0].folder.exists() and outputs[1].folder.exists()
