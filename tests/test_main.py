"""The command line (pipeline.__main__): run folders unique within a second, none left by a failed start."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import runner
from pipeline.__main__ import remove_failed_start
from pipeline.core.runs.context import RunContext
from pipeline.core.vocabulary.errors import MissingInputError
from testkit.pipeline_helpers import REPO, compose_config, data_overrides

TINY = ["dataset.subjects=1", "dataset.tasks=[1]", "dataset.reps=1", "rerun=off"]


def start_cli(args: list[str], cwd: Path) -> subprocess.Popen:
    """``python -m pipeline ARGS`` from ``cwd`` (this checkout on the path), not waited for."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def run_folders(launch_dir: Path) -> list[Path]:
    """Every folder under ``outputs/runs/<date>/`` of a launch directory."""
    return sorted(p for p in (launch_dir / "outputs" / "runs").glob("*/*"))


def test_runs_started_together_get_their_own_folders(tmp_path) -> None:
    procs = [
        start_cli(["+stage=synth", *data_overrides(tmp_path, name), *TINY], tmp_path)
        for name in ("a", "b")
    ]
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
    # Started together, the two usually share the second of their folder names; the process id sets them apart.
    names = {str(proc.pid): name for proc, name in zip(procs, ("a", "b"), strict=True)}
    folders = run_folders(tmp_path)
    assert sorted(f.name.rsplit("-", 1)[1] for f in folders) == sorted(names)
    for folder in folders:
        name = names[folder.name.rsplit("-", 1)[1]]
        other = "b" if name == "a" else "a"
        log = (folder / "pipeline.log").read_text()
        assert "stage synth done" in log and f"/raw/{name}" in log  # each run logs into its own folder only
        assert f"/raw/{other}" not in log


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["+stage=calibrate", "compute.n_jobs=0"], "compute.n_jobs must be >= 1, or -1 for all cores"),
        (["+stage=calibrate", "compute.scheduler_address=localhost"], "compute.scheduler_address must be"),
        (["+stage=identify", f"compute.scheduler_address=127.0.0.1:{closed_port()}", "compute.connect_timeout_s=1"],
         "no Dask scheduler answers there within 1 s"),
        (["+stage=calibrate"], "run `python -m pipeline +stage=synth` first"),
    ],
    ids=["n_jobs=0", "malformed-address", "unreachable-address", "missing-input"],
)
def test_a_failed_start_is_one_line_and_leaves_no_run_folder(tmp_path, args, message) -> None:
    proc = start_cli([*data_overrides(tmp_path), *args], tmp_path)  # args last: they win
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 2
    assert message in out + err and "Traceback" not in out + err
    assert run_folders(tmp_path) == [] and not list((tmp_path / "outputs" / "runs").glob("*"))


def test_a_config_that_does_not_compose_leaves_no_run_folder(tmp_path) -> None:
    proc = start_cli(["+stage=synth", "datset.name=x", *data_overrides(tmp_path)], tmp_path)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1 and "datset" in err
    assert not (tmp_path / "outputs").exists()


def test_the_runner_says_when_a_stage_starts_work(tiny_dataset, tmp_path) -> None:
    started: list[str] = []
    cfg = compose_config(["+stage=identify", *data_overrides(tmp_path)])
    with pytest.raises(MissingInputError):
        runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=started.append)
    assert started == []
    cfg = compose_config(["+stage=synth", *tiny_dataset.overrides])  # the dataset is there: synth keeps it
    runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=started.append)
    assert started == ["synth"]


def test_only_what_hydra_made_is_removed(tmp_path) -> None:
    runs = tmp_path / "outputs" / "runs"
    lone = runs / "2026-01-01" / "10-00-00-1"
    shared = runs / "2026-01-01" / "10-00-00-2"
    for folder in (lone, shared):
        (folder / ".hydra").mkdir(parents=True)
        (folder / ".hydra" / "config.yaml").write_text("x")
        (folder / "pipeline.log").write_text("log")
    (shared / "notes.txt").write_text("mine")
    remove_failed_start(shared, ".hydra", tmp_path)
    assert sorted(p.name for p in shared.iterdir()) == ["notes.txt", "pipeline.log"]  # not its log handler's file
    remove_failed_start(lone, ".hydra", tmp_path)  # its log is no handler's file either: kept, so is the folder
    assert (lone / "pipeline.log").exists()
    (lone / "pipeline.log").unlink()
    (shared / "notes.txt").unlink()
    (shared / "pipeline.log").unlink()
    remove_failed_start(lone, ".hydra", tmp_path)
    assert not lone.exists() and (runs / "2026-01-01").exists()  # the date folder still holds `shared`
    remove_failed_start(shared, None, tmp_path)
    assert not (runs / "2026-01-01").exists() and runs.is_dir()  # outputs/runs itself stays


EXIT_SCRIPT = """
import atexit, logging, sys, threading, time
from pipeline.__main__ import exit_without_teardown
logging.basicConfig(filename=sys.argv[1], level=logging.INFO)
atexit.register(lambda: print("atexit handler ran", flush=True))
print("buffered line", end="")  # no newline, no flush: it must still come out
logging.getLogger("t").info("logged before the exit")
if sys.argv[2] == "thread":
    threading.Thread(target=lambda: (time.sleep(0.5), print(" thread finished", end=""))).start()
exit_without_teardown(3)
"""


@pytest.mark.parametrize("thread", ["none", "thread"])
def test_the_fast_exit_keeps_exit_handlers_logs_output_and_live_threads(tmp_path, thread) -> None:
    log_file = tmp_path / "run.log"
    proc = subprocess.run([sys.executable, "-c", EXIT_SCRIPT, str(log_file), thread], cwd=REPO, text=True,
                          capture_output=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 3
    assert "buffered line" in proc.stdout and "atexit handler ran" in proc.stdout
    assert ("thread finished" in proc.stdout) == (thread == "thread")  # a live thread is waited for
    assert "logged before the exit" in log_file.read_text()


IMPORT_SCRIPT = """
import gc, importlib, json, os, pkgutil, sys
from pathlib import Path

def children():
    tasks = Path(f"/proc/{os.getpid()}/task")
    return sorted(int(c) for t in tasks.iterdir() for c in (t / "children").read_text().split())

import pipeline.__main__
from pipeline.core.runs import mlflow_sidecar
seen = {"command line": [gc.isenabled(), children(), mlflow_sidecar._PREFETCHED is None]}
import pipeline
for module in pkgutil.walk_packages(pipeline.__path__, "pipeline."):
    importlib.import_module(module.name)
seen["every module"] = [gc.isenabled(), children(), mlflow_sidecar._PREFETCHED is None]
print(json.dumps(seen))
"""


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_importing_the_command_line_or_any_module_runs_nothing() -> None:
    """No module turns the garbage collector off or starts a process when imported: the command line does, in main."""
    import json

    proc = subprocess.run([sys.executable, "-c", IMPORT_SCRIPT], cwd=REPO, text=True, capture_output=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen == {"command line": [True, [], True], "every module": [True, [], True]}


START_SCRIPT = """
import gc, json, sys, types
import pipeline
from pipeline.core.runs import mlflow_sidecar

seen = {}

def prefetch():  # what the command line's start-up has done when it starts the MLflow helper
    seen["prefetch"] = {"gc": gc.isenabled(), "hydra": "hydra" in sys.modules,
                        "config": "pipeline.config" in sys.modules}

def run(cfg, ctx, on_start=None):  # the runner, as the first stage starts
    seen["start-up"] = {"gc": gc.isenabled()}
    on_start("synth")
    seen["first stage"] = {"gc": gc.isenabled(), "frozen": gc.get_freeze_count() > 0}
    print(json.dumps(seen), flush=True)
    return ctx

mlflow_sidecar.prefetch = prefetch
sys.modules["pipeline.runner"] = pipeline.runner = types.SimpleNamespace(run=run)
sys.argv = ["pipeline", *sys.argv[1:]]
import runpy
runpy.run_module("pipeline", run_name="__main__", alter_sys=True)
"""


def test_the_command_line_starts_the_helper_first_and_collects_from_the_first_stage(tmp_path) -> None:
    """``python -m pipeline``: the MLflow helper starts before Hydra is imported, the collector is off until the
    first stage starts work, then on (the start-up heap frozen)."""
    import json

    args = ["+stage=synth", *data_overrides(tmp_path), f"hydra.run.dir={tmp_path / 'run'}"]
    proc = subprocess.run([sys.executable, "-c", START_SCRIPT, *args], cwd=REPO, text=True, capture_output=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen == {"prefetch": {"gc": False, "hydra": False, "config": False}, "start-up": {"gc": False},
                    "first stage": {"gc": True, "frozen": True}}
