"""The parallel map (pipeline.core.runs.parallel) on a real Dask cluster, and the start-up checks of ``compute.*``.

The scheduler is a real ``LocalCluster`` on 127.0.0.1; its workers are real
``dask worker`` processes without a nanny (so a killed worker stays dead, as
on a remote machine), started here with this checkout on their path. A job
kills its own worker with SIGKILL when it claims a token file: exactly one
worker dies, mid-run, whatever the timing.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import ComputeConfig
from pipeline.core.runs.parallel import map_subjects
from pipeline.core.vocabulary.errors import ClusterError, ConfigError
from testkit.pipeline_helpers import REPO, STARTUP_ERRORS, check_start_up

#: A hang guard for runs that must stop on their own (far above their timeouts; not a speed check).
HANG_GUARD_S = 120


@dataclass(frozen=True)
class Job:
    """A test job's record: its number, and the token file whose claim kills the job's process."""

    i: int
    token: str | None = None


def job(record: Job) -> tuple[int, int, np.ndarray]:
    """One job: ``(i, the pid that ran it, numbers of i)``; kills its process if it claims ``token``."""
    i, token = record.i, record.token
    if token is not None:
        try:
            os.rename(token, token + ".taken")  # atomic: one job only ever claims it
        except FileNotFoundError:
            pass
        else:
            os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.1)
    return i, os.getpid(), np.random.default_rng(i).standard_normal(4)


@pytest.fixture
def scheduler() -> Iterator[str]:
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, host="127.0.0.1", protocol="tcp", dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


@contextlib.contextmanager
def workers(address: str, n: int, folder: Path) -> Iterator[list[subprocess.Popen]]:
    """``n`` single-threaded worker processes of the scheduler at ``address``."""
    from distributed import Client

    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    command = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--no-nanny", "--nthreads", "1",
               "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(folder)]
    procs = []
    try:
        for k in range(n):
            with open(folder / f"worker-{k}.log", "w") as out:
                procs.append(subprocess.Popen(command, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT))
        with Client(address, set_as_default=False) as client:
            client.wait_for_workers(n, timeout=HANG_GUARD_S)
        yield procs
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()


def on_cluster(address: str, **kw) -> ComputeConfig:
    return ComputeConfig(scheduler_address=address, progress=False, **kw)


def plain(results: list) -> list:
    return [(i, values.tolist()) for i, _, values in results]


def test_jobs_run_on_a_single_threaded_worker_not_in_the_client(scheduler, tmp_path, caplog) -> None:
    caplog.set_level(logging.INFO, logger="pipeline.core.runs.parallel")
    jobs = [Job(i) for i in range(5)]
    with workers(scheduler, 1, tmp_path / "dask") as procs:
        results = list(map_subjects(job, jobs, on_cluster(scheduler), desc="test"))
    assert [r[0] for r in results] == list(range(5))  # submission order
    assert {r[1] for r in results} == {procs[0].pid} != {os.getpid()}
    assert f"running on the Dask cluster at {scheduler}: 1 worker(s), 1 thread(s)" in caplog.text
    local = list(map_subjects(job, jobs, ComputeConfig(n_jobs=1, progress=False), desc="test"))
    assert plain(results) == plain(local)


def test_a_killed_worker_s_jobs_finish_on_the_other(scheduler, tmp_path) -> None:
    token = tmp_path / "kill-one-worker"
    token.touch()
    jobs = [Job(i, str(token) if i == 2 else None) for i in range(8)]
    with workers(scheduler, 2, tmp_path / "dask") as procs:
        results = list(map_subjects(job, jobs, on_cluster(scheduler), desc="test"))
        died = [p for p in procs if p.poll() is not None]
    assert not token.exists() and len(died) == 1 and died[0].returncode == -signal.SIGKILL
    (survivor,) = [p.pid for p in procs if p is not died[0]]
    assert results[2][1] == survivor  # the killed job ran again on the other worker
    local = list(map_subjects(job, [Job(i) for i in range(8)], ComputeConfig(n_jobs=1, progress=False), desc="test"))
    assert plain(results) == plain(local)


def test_no_worker_left_stops_the_run_with_a_clear_error(scheduler, tmp_path) -> None:
    token = tmp_path / "kill-the-worker"
    token.touch()
    jobs = [Job(i, str(token) if i == 1 else None) for i in range(4)]
    cfg = on_cluster(scheduler, worker_timeout_s=2.0)
    outcome: list[BaseException] = []

    def run() -> None:
        try:
            list(map_subjects(job, jobs, cfg, desc="test"))
        except BaseException as exc:  # noqa: BLE001  (checked below)
            outcome.append(exc)

    with workers(scheduler, 1, tmp_path / "dask"):
        thread = threading.Thread(target=run, daemon=True)  # daemon: a hang fails the test, not the session
        thread.start()
        thread.join(HANG_GUARD_S)
    assert not thread.is_alive(), "the run hangs with no worker left"
    assert not token.exists()
    (error,) = outcome
    assert isinstance(error, ClusterError)
    assert f"the Dask cluster at {scheduler} has had no worker for 2 s (compute.worker_timeout_s)" in str(error)


def test_a_reachable_scheduler_passes_start_up(scheduler) -> None:
    check_start_up("identify", [f"compute.scheduler_address={scheduler}"])
    check_start_up("calibrate", [f"compute.scheduler_address={scheduler.removeprefix('tcp://')}"])


def test_an_unreachable_scheduler_fails_at_start_up_naming_the_key() -> None:
    with socket.socket() as s:  # a local port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match=rf"compute.scheduler_address='tcp://127.0.0.1:{port}': no Dask scheduler"):
        check_start_up("calibrate",
                       [f"compute.scheduler_address=tcp://127.0.0.1:{port}", "compute.connect_timeout_s=1"])


def test_a_port_that_never_answers_fails_at_start_up_and_does_not_hang() -> None:
    with socket.socket() as server:  # accepts connections (the kernel does) but never says a word
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        with pytest.raises(ConfigError, match="no Dask scheduler answers there within 1 s"):
            check_start_up("identify", [f"compute.scheduler_address={address}", "compute.connect_timeout_s=1"])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("compute.scheduler_address=localhost", "compute.scheduler_address"),
        ("compute.scheduler_address=tcp://localhost", "compute.scheduler_address"),
        ("compute.scheduler_address=tcp://10.0.0.5:99999", "compute.scheduler_address"),
        ("compute.scheduler_address=http://10.0.0.5:8786", "compute.scheduler_address"),
        ("compute.scheduler_address=''", "compute.scheduler_address"),
        ("compute.n_jobs=0", "compute.n_jobs"),
        ("compute.n_jobs=-2", "compute.n_jobs"),
        ("compute.connect_timeout_s=0", "compute.connect_timeout_s"),
        ("compute.worker_timeout_s=-1", "compute.worker_timeout_s"),
    ],
)
def test_bad_compute_options_fail_at_start_up(override: str, message: str) -> None:
    with pytest.raises(STARTUP_ERRORS, match=message):
        check_start_up("synth", [override])


def test_log_lines_do_not_break_the_progress_bar(capsys) -> None:
    handler = logging.StreamHandler(sys.stderr)  # a console handler, as Hydra's
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        for i in map_subjects(int, list(range(3)), ComputeConfig(n_jobs=1, progress=True), desc="bar"):
            logging.getLogger("pipeline.test").warning("subject %d done", i)
    finally:
        root.removeHandler(handler)
    lines = [line for line in capsys.readouterr().err.split("\n") if "done" in line]
    assert len(lines) == 3
    assert all(line.rsplit("\r", 1)[-1].startswith("subject") for line in lines)  # not glued to a bar


def test_a_lost_scheduler_stops_the_run_with_a_clear_error(tmp_path) -> None:
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=0, host="127.0.0.1", protocol="tcp", dashboard_address=":0")
    address = cluster.scheduler_address
    jobs = [Job(i) for i in range(40)]
    try:
        with (workers(address, 1, tmp_path / "dask"),
              pytest.raises(ClusterError, match=f"lost the Dask scheduler at {address}")):
            for i, _, _ in map_subjects(job, jobs, on_cluster(address), desc="test"):
                if i == 1:
                    cluster.close()
    finally:
        cluster.close()


def test_a_job_that_kills_its_workers_is_a_clear_error(tmp_path) -> None:
    import dask
    from distributed import LocalCluster

    token = tmp_path / "kill-one-worker"
    token.touch()
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            LocalCluster(n_workers=0, host="127.0.0.1", protocol="tcp", dashboard_address=":0") as cluster:
        address = cluster.scheduler_address
        with workers(address, 2, tmp_path / "dask"):
            jobs = [Job(i, str(token) if i == 1 else None) for i in range(4)]
            killed = rf"a test job killed 1 worker\(s\) of the Dask cluster at {address}"
            with pytest.raises(ClusterError, match=killed):
                list(map_subjects(job, jobs, on_cluster(address), desc="test"))


def started(i: int, folder: str) -> tuple[int, int]:
    """A local job: marks that it started, then returns ``(i, its pid)``."""
    Path(folder, f"started-{i}").touch()
    time.sleep(0.05)
    return i, os.getpid()


def test_the_local_pool_runs_no_further_ahead_than_the_caller_takes(tmp_path) -> None:
    """Results come in order from several processes, and a slow caller holds only a few of them (not every
    subject's)."""
    from pipeline.core.runs.parallel import IN_FLIGHT_PER_WORKER, map_local

    jobs = [(i, str(tmp_path)) for i in range(16)]
    results = map_local(started, jobs, 2)
    first = next(results)
    time.sleep(2.0)  # the caller is busy: a pool that ran ahead would start every job meanwhile
    n_started = len(list(tmp_path.glob("started-*")))
    rest = list(results)
    assert [r[0] for r in [first, *rest]] == list(range(16))
    assert len({r[1] for r in [first, *rest]}) == 2 and os.getpid() not in {r[1] for r in rest}
    assert n_started <= IN_FLIGHT_PER_WORKER * 2 + 1


def _worker_pid(_: int) -> int:
    return os.getpid()


def _children(pid: int) -> set[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return {int(c) for c in path.read_text().split()} if path.exists() else set()


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_released_workers_are_gone_and_the_pool_is_made_anew() -> None:
    from pipeline.core.runs.parallel import map_local, release_workers

    workers = set(map_local(_worker_pid, [(i,) for i in range(6)], 2))
    assert os.getpid() not in workers and workers <= _children(os.getpid())
    release_workers()
    deadline = time.monotonic() + 10
    while workers & _children(os.getpid()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not workers & _children(os.getpid())  # killed, not left idle
    assert not [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    again = set(map_local(_worker_pid, [(i,) for i in range(4)], 2))
    assert again and not again & workers  # a new pool of new processes
    release_workers()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_worker_initialised_by_die_with_parent_ends_with_its_parent() -> None:
    """A parent that starts a child armed by die_with_parent, then is killed alone: the child ends too; a child
    armed for a parent that is not its own ends at once."""
    import psutil

    child = ("import sys, time; from pipeline.core.runs.parallel import die_with_parent; "
             "die_with_parent(int(sys.argv[1])); print('armed', flush=True); time.sleep(60)")
    parent = ("import os, subprocess, sys, time; "
              f"c = subprocess.Popen([sys.executable, '-c', {child!r}, str(os.getpid())]); "
              "print(c.pid, flush=True); time.sleep(60)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = subprocess.Popen([sys.executable, "-c", parent], env=env, stdout=subprocess.PIPE, text=True)
    try:
        worker = psutil.Process(int(run.stdout.readline()))
        time.sleep(2.0)  # armed
        assert worker.is_running()
        run.kill()  # the parent alone
        run.wait()
        worker.wait(timeout=10)  # raises psutil.TimeoutExpired if it outlives its parent
    finally:
        run.kill()
    stray = subprocess.run([sys.executable, "-c", child, "1"], env=env, capture_output=True, text=True, timeout=60)
    assert stray.returncode == -signal.SIGKILL and "armed" not in stray.stdout
