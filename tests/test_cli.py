"""The command line: Hydra stage runner, config validation at start-up, sweeps."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline import runner
from pipeline.config import resolve_config
from pipeline.core.runs.context import RunContext
from pipeline.core.vocabulary.errors import ConfigError
from testkit.pipeline_helpers import REPO, compose_config, data_overrides, run_cli, run_stage


def test_help_lists_every_stage() -> None:
    result = run_cli(["--help"])
    assert result.returncode == 0, result.stderr
    for stage in ("all", *runner.STAGE_NAMES):
        assert stage in result.stdout
    assert "+stage=" in result.stdout


def test_misspelt_key_fails_at_start_up_naming_it(tmp_path: Path) -> None:
    result = run_cli(["+stage=synth", "datset.name=x", f"hydra.run.dir={tmp_path}"])
    assert result.returncode != 0
    assert "datset" in result.stderr


def test_wrong_type_fails_at_start_up_naming_the_key(tmp_path: Path) -> None:
    result = run_cli(["+stage=synth", "synth.noise_mm=loud", f"hydra.run.dir={tmp_path}"])
    assert result.returncode != 0
    assert "synth.noise_mm" in result.stderr


def test_no_stage_and_unknown_stage_are_clear_errors(tmp_path: Path) -> None:
    cfg = compose_config(data_overrides(tmp_path))
    with pytest.raises(ConfigError, match=r"add \+stage=<name>"):
        runner.run(cfg, None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown stage 'fly'"):
        runner.stages_to_run("fly")


def test_missing_input_names_the_stage_to_run_first(tmp_path: Path) -> None:
    from pipeline.core.vocabulary.errors import MissingInputError

    with pytest.raises(MissingInputError, match=r"\+stage=synth"):
        run_stage("calibrate", data_overrides(tmp_path), tmp_path / "run")


def test_a_failed_stage_exits_2_with_the_message(tmp_path: Path) -> None:
    args = ["+stage=synth", *data_overrides(tmp_path), "dataset.tasks=[99]", f"hydra.run.dir={tmp_path / 'run'}"]
    result = run_cli(args)
    assert result.returncode == 2
    assert "unknown task id(s) [99]" in result.stderr + result.stdout


def test_multirun_sweep_puts_each_job_in_a_folder_named_by_its_overrides(tmp_path: Path) -> None:
    sweep = tmp_path / "multirun"
    args = [
        "-m", "+stage=synth", *data_overrides(tmp_path), "dataset.subjects=1", "dataset.tasks=[1]",
        "dataset.reps=1", "rerun=off", "dataset.name=a,b", f"hydra.sweep.dir={sweep}",
    ]
    result = run_cli(args)
    assert result.returncode == 0, result.stderr[-2000:]
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert any("dataset.name=a" in j for j in jobs) and any("dataset.name=b" in j for j in jobs)
    assert len(jobs) == 2 and not any("paths." in j for j in jobs)  # machine paths stay out of the names
    assert (tmp_path / "raw" / "a" / "latest" / "markers.parquet").exists()  # the alias of the newest key
    assert (tmp_path / "raw" / "b" / "latest" / "markers.parquet").exists()


def test_default_run_folder_is_under_outputs() -> None:
    cfg = compose_config([])
    assert REPO / "conf" / "config.yaml"
    from omegaconf import OmegaConf

    conf = OmegaConf.load(REPO / "conf" / "config.yaml")
    assert str(conf.hydra.run.dir).startswith("outputs/")
    assert str(conf.hydra.sweep.dir).startswith("outputs/multirun")
    assert cfg.stage is None


def test_a_run_removes_the_temporaries_of_killed_runs_only(tiny_dataset, tmp_path) -> None:
    """A killed run's half-written folders (its pid is gone) are removed at the next start; a live run's stay."""
    import os
    import socket
    import subprocess
    import sys

    from pipeline.core.io.files import temporary_name
    from testkit.pipeline_helpers import run_stage

    dead_pid = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                                  capture_output=True, text=True).stdout)
    host = socket.gethostname().replace("-", "_")
    processed = tmp_path / "processed"
    stale = processed / "tiny" / f".tmp-{host}-{dead_pid}-0badf00d-joints"
    stale.mkdir(parents=True)
    (stale / "subject-01.parquet").write_bytes(b"half")
    live = processed / "tiny" / temporary_name("calibration.parquet")
    live.write_bytes(b"being written")
    # A raw dataset's temporary folder (data/raw/<name>/.tmp-...-<key>) is cleaned the same way.
    stale_raw = tiny_dataset.raw_dir.parent / f".tmp-{host}-{dead_pid}-0badf00d-{tiny_dataset.raw_dir.name}"
    (stale_raw / "truth").mkdir(parents=True)
    (stale_raw / "markers.parquet").write_bytes(b"half")
    live_raw = tiny_dataset.raw_dir.parent / temporary_name(tiny_dataset.raw_dir.name)
    live_raw.mkdir()
    overrides = [o for o in tiny_dataset.overrides if not o.startswith("paths.processed=")]
    try:
        run_stage("calibrate", overrides + [f"paths.processed={processed}", "rerun=off"], tmp_path / "run")
        assert not stale.exists() and not stale_raw.exists()
        assert live.exists() and f"-{os.getpid()}-" in live.name
        assert live_raw.is_dir()
    finally:
        live_raw.rmdir()  # the session's dataset folder as it was
    assert not list(tiny_dataset.raw_dir.parent.rglob(".tmp-*"))


def test_a_failed_sweep_job_is_marked_and_does_not_cut_off_the_others(tmp_path) -> None:
    """-m over dataset.subjects=1,0: job 0 fails at start-up, job 1 writes its dataset; the sweep exits 2."""
    import os
    import subprocess
    import sys

    from testkit.pipeline_helpers import REPO, data_overrides

    cmd = [sys.executable, "-m", "pipeline", "-m", "+stage=synth", *data_overrides(tmp_path, name="sweep"),
           "dataset.subjects=1,0", "dataset.tasks=[1]", "dataset.reps=1", "rerun=off",
           f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    proc = subprocess.run(cmd, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    failed = sorted(p.parent for p in (tmp_path / "sweep").rglob("FAILED"))
    assert len(failed) == 1 and "dataset.subjects=0" in failed[0].name
    assert "dataset.subjects must be at least 1" in (failed[0] / "FAILED").read_text()
    assert (tmp_path / "raw" / "sweep" / "latest" / "manifest.json").exists()  # the other job completed
    assert "1 sweep job(s) failed" in proc.stderr + proc.stdout


def test_a_list_of_stages_runs_them_in_pipeline_order() -> None:
    cfg = resolve_config(compose_config(["+stage=[identify,synth,calibrate]"]))
    assert cfg.stage.name == "identify,synth,calibrate"
    assert [s.name for s in runner.stages_to_run(cfg.stage.name)] == ["synth", "calibrate", "identify"]
    assert [s.name for s in runner.stages_to_run("all")] == list(runner.STAGE_NAMES)
    with pytest.raises(ConfigError, match="unknown stage 'fly'"):
        runner.stages_to_run("synth,fly")


class _Started(Exception):
    """Raised as the first stage starts work: the start-up checks are behind."""


def _start(name: str) -> None:
    raise _Started(name)


def test_every_stage_checks_its_inputs_before_any_starts(tmp_path: Path) -> None:
    """Earlier stages of the same run count as present; a missing input of a later one fails before the first starts."""
    from pipeline.core.vocabulary.errors import MissingInputError

    overrides = data_overrides(tmp_path)
    cfg = compose_config(["+stage=[synth,calibrate,identify,normalize,fpca]", *overrides])
    with pytest.raises(_Started, match="synth"):
        runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=_start)
    cfg = compose_config(["+stage=[synth,calibrate,normalize]", *overrides])
    with pytest.raises(MissingInputError, match=r"'normalize' needs the identify output .* \+stage=identify"):
        runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=_start)
    assert not (tmp_path / "raw" / "tiny").exists()  # synth did not start
