"""MLflow in a helper process (the pipeline's experiment tracking, :mod:`pipeline.core.runs.tracking`).

MLflow's import takes seconds. The command line starts this process
first thing (:func:`prefetch`), so the import runs on the other core while the
pipeline starts, composes its config and works; the pipeline talks to it with
one JSON line per request and per answer over its stdin and stdout. This
module imports nothing of the pipeline beyond a lock and the error type, so
the process starts light.

Opening a store also sets its experiment up for model development
(:data:`EXPERIMENT_KIND`) and ends the runs that crashed processes left
``RUNNING`` (:func:`end_stale_runs`): each run carries the host, process id
and process start of the pipeline that owns it (:func:`owner_tags`), and a run
whose process is gone is marked ``KILLED``; one whose process still runs, or
runs on another host, is left alone. Every write to the store is retried with
a growing pause (a SQLite store locked by another writer) before it counts as
failed, and an answer says in one line what could not be recorded.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, TypeVar

from pipeline.core.io.locks import exclusive_lock
from pipeline.core.vocabulary.errors import TrackingError

if TYPE_CHECKING:
    from mlflow.tracking import MlflowClient

_PREFETCHED: Sidecar | None = None
_T = TypeVar("_T")

#: The experiment tag that makes the MLflow 3 UI open an experiment on its runs ("Model training"),
#: not on the GenAI pages it shows an experiment without this tag.
EXPERIMENT_KIND = ("mlflow.experimentKind", "custom_model_development")
#: Run tags naming the process that owns a run (:func:`owner_tags`).
HOST_TAG, PID_TAG, PROCESS_START_TAG = "pipeline.host", "pipeline.pid", "pipeline.process_start"
#: Pauses between attempts at one write to the store, as fractions of the time a write may take in all
#: (``tracking.lock_timeout_s``); the rest of that time the attempts wait on a locked SQLite store.
RETRY_PAUSES = (0.05, 0.1, 0.2)
RETRY_DELAYS_S = tuple(60.0 * f for f in RETRY_PAUSES)
#: Params, tags and metrics per ``log_batch`` call (MLflow refuses more than 100 params or tags in one).
BATCH = 100


def process_start(pid: int) -> str | None:
    """When process ``pid`` started (clock ticks since boot, from ``/proc``), or None where that cannot be read.

    With the pid it tells a process apart from a later one that reuses the pid.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # the name in parentheses may hold spaces
    return None if fields[0] == "Z" else fields[19]  # a zombie has ended; field 22 of stat is the start time


def owner_tags(pid: int | None = None) -> dict[str, str]:
    """The tags naming the process that owns a run: host, pid and (on Linux) the process's start."""
    pid = os.getpid() if pid is None else pid
    tags = {HOST_TAG: socket.gethostname(), PID_TAG: str(pid)}
    start = process_start(pid)
    if start is not None:
        tags[PROCESS_START_TAG] = start
    return tags


def owner_alive(tags: dict[str, str]) -> bool | None:
    """Whether the process a run's tags name still runs: None when that cannot be told (no tags, another host)."""
    if tags.get(HOST_TAG) != socket.gethostname() or not tags.get(PID_TAG, "").isdigit():
        return None
    pid = int(tags[PID_TAG])
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, owned by another user
    recorded, now = tags.get(PROCESS_START_TAG), process_start(pid)
    if recorded is not None and Path("/proc").is_dir():
        return now == recorded  # another process under the same pid (or a zombie) is not the owner
    return True


def retry_schedule(total_s: float) -> tuple[tuple[float, ...], int]:
    """The pauses between attempts (s) and each attempt's SQLite busy timeout (ms) for ``total_s`` in all."""
    delays = tuple(total_s * f for f in RETRY_PAUSES)
    busy_ms = max(50, int(1000 * (total_s - sum(delays)) / (len(delays) + 1)))
    return delays, busy_ms


def cap_busy_timeout(busy_ms: int) -> None:
    """Make every SQLite session wait ``busy_ms`` for a lock (MLflow sets a fixed 20 s on each session).

    The retries (:func:`retry`) then share the time a write may take, instead
    of one attempt taking it all.
    """
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    def rewrite(conn: Any, cursor: Any, statement: str, parameters: Any, context: Any, executemany: bool) -> Any:
        if statement.lstrip().upper().startswith("PRAGMA BUSY_TIMEOUT"):
            statement = f"PRAGMA busy_timeout = {busy_ms};"
        return statement, parameters

    event.listen(Engine, "before_cursor_execute", rewrite, retval=True)


def one_line(exc: BaseException) -> str:
    """An error in one short line: its type and first line, without the SQL statement SQLAlchemy appends."""
    text = str(exc).split("[SQL:", 1)[0].split("(Background on this error", 1)[0]
    first = next((line.strip() for line in text.splitlines() if line.strip()), "")
    return f"{type(exc).__name__}: {first[:240]}" if first else type(exc).__name__


def retry(call: Callable[[], _T], delays_s: Sequence[float] = RETRY_DELAYS_S) -> _T:
    """``call()``, tried again after each pause in ``delays_s`` while it raises; the last failure is raised."""
    for delay in delays_s:
        try:
            return call()
        except Exception:  # noqa: BLE001 - a locked or busy store raises many kinds; the last attempt reports
            time.sleep(delay)
    return call()


def prefetch() -> None:
    """Start the helper process now (the command line does, before anything else); :func:`take` hands it out once."""
    global _PREFETCHED
    if _PREFETCHED is None:
        _PREFETCHED = Sidecar()


def take() -> Sidecar:
    """The prefetched helper process, or a new one."""
    global _PREFETCHED
    sidecar, _PREFETCHED = _PREFETCHED, None
    return sidecar if sidecar is not None and sidecar.proc.poll() is None else Sidecar()


def discard() -> None:
    """Stop a prefetched helper that no run will use (tracking disabled).

    Killed, not asked to finish: it has opened no store yet, and would
    otherwise first finish importing MLflow (seconds on a slow machine).
    """
    global _PREFETCHED
    if _PREFETCHED is not None:
        _PREFETCHED.kill()
        _PREFETCHED = None


@contextmanager
def _store_lock(uri: str) -> Iterator[None]:
    """Serialise opening a SQLite store: parallel sweep jobs would otherwise race to create its tables."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    lock = Path(uri[len("sqlite:///"):]).with_suffix(".lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        lock.touch(exist_ok=True)
    except OSError:
        yield  # the store's folder is unusable: opening it reports that
        return
    with exclusive_lock(lock):
        yield


def open_client(uri: str, experiment: str) -> tuple[MlflowClient, str]:
    """An MLflow client on ``uri`` and the id of ``experiment`` (created if new); TrackingError if it fails.

    The experiment is tagged for model development (:data:`EXPERIMENT_KIND`) unless it already has a kind.
    """
    with _store_lock(uri):
        return _open_client(uri, experiment)


def end_stale_runs(client: MlflowClient, experiment_id: str) -> list[str]:
    """Mark ``KILLED`` the experiment's ``RUNNING`` runs whose owning process has ended; their names.

    Only a run whose :func:`owner_tags` name a process of this host that no
    longer runs is ended; a run whose process is alive, runs elsewhere, or
    carries no owner tags is left as it is.
    """
    ended = []
    for run in client.search_runs([experiment_id], filter_string="attributes.status = 'RUNNING'", max_results=1000):
        if owner_alive(run.data.tags) is False:
            client.set_tag(run.info.run_id, "pipeline.ended",
                           f"marked KILLED by a later run: its process {run.data.tags[PID_TAG]} had ended")
            client.set_terminated(run.info.run_id, "KILLED")
            ended.append(run.info.run_name or run.info.run_id)
    return ended


def _open_client(uri: str, experiment: str) -> tuple[MlflowClient, str]:
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")  # an unreachable server fails at once
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    try:
        from mlflow.exceptions import MlflowException
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=uri)
        exp = client.get_experiment_by_name(experiment)
        if exp is None:
            location = None
            if uri.startswith("sqlite:///"):
                location = (Path(uri[len("sqlite:///"):]).parent / "mlartifacts" / experiment).resolve().as_uri()
            try:
                exp_id = client.create_experiment(experiment, artifact_location=location, tags=dict([EXPERIMENT_KIND]))
                return client, exp_id
            except MlflowException:  # another sweep job created it meanwhile
                exp = client.get_experiment_by_name(experiment)
                if exp is None:
                    raise
        if EXPERIMENT_KIND[0] not in exp.tags:  # made before the tag was set; a kind chosen by hand is kept
            client.set_experiment_tag(exp.experiment_id, *EXPERIMENT_KIND)
        return client, exp.experiment_id
    except Exception as exc:  # noqa: BLE001 - any failure to open the store is reported in one line
        raise TrackingError(f"tracking.uri={uri}: cannot open the MLflow store ({one_line(exc)}); "
                            "fix the URI, or set tracking.enabled=false (or tracking.required=false to run "
                            "untracked when it fails)") from None


class Sidecar:
    """MLflow in a helper process: its slow import runs on another core while the run starts.

    The process (``python -m pipeline.core.runs.mlflow_sidecar``) imports MLflow as
    soon as it starts, then opens the store it is told (:meth:`open`) and says
    whether it could; then it starts the run when asked and, at the end, logs
    what it is sent and ends the run. One JSON line per request and per answer.
    """

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pipeline.core.runs.mlflow_sidecar"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        # A reader thread turns the answers into a queue: a buffered readline behind select()
        # would miss a second answer already read into the buffer.
        self._answers: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    @property
    def _stdin(self) -> IO[str]:
        assert self.proc.stdin is not None  # opened with stdin=PIPE
        return self.proc.stdin

    def _read(self) -> None:
        assert self.proc.stdout is not None  # opened with stdout=PIPE
        for line in self.proc.stdout:
            self._answers.put(line)
        self._answers.put("")  # the process ended

    def open(self, uri: str, experiment: str, lock_timeout_s: float = 60.0) -> None:
        """Tell the process which store to open (it answers ``ready`` once it has) and how long a write may take."""
        self.send({"uri": uri, "experiment": experiment, "lock_timeout_s": lock_timeout_s})

    def answer(self, timeout_s: float) -> dict[str, Any]:
        """The next answer (JSON line), or an error when none comes within ``timeout_s``."""
        try:
            line = self._answers.get(timeout=timeout_s)
        except queue.Empty:
            line = None
        if not line:
            self.stop()
            why = "ended without answering" if line == "" else f"gave no answer within {timeout_s:.0f} s"
            return {"ok": False, "error": f"the MLflow helper process {why}"}
        message: dict[str, Any] = json.loads(line)
        return message

    def send(self, message: dict[str, Any]) -> bool:
        """Write one request line; False if the process is gone."""
        try:
            self._stdin.write(json.dumps(message) + "\n")
            self._stdin.flush()
        except (BrokenPipeError, OSError):
            return False
        return True

    def ask(self, message: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """Send a request and wait up to ``timeout_s`` for its answer (an ``ok: false`` answer if none comes)."""
        if not self.send(message):
            return {"ok": False, "error": "the MLflow helper process is gone"}
        return self.answer(timeout_s)

    def kill(self) -> None:
        """End the process at once (it holds nothing that needs closing)."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self._stdin.close()

    def stop(self) -> None:
        """Close the process's input (it finishes and exits), killing it if it does not exit within 10 s."""
        if self.proc.poll() is None:
            try:
                self._stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()


def _batches(items: list[Any]) -> Iterator[list[Any]]:
    for i in range(0, len(items), BATCH):
        yield items[i:i + BATCH]


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


class _Recorder:
    """One run's writes to the store, each retried (:func:`retry`); after one fails for good the rest are skipped."""

    def __init__(self, client: MlflowClient, delays_s: Sequence[float]) -> None:
        self.client, self.delays_s = client, tuple(delays_s)
        self.error: str | None = None  # the failure that stopped recording (one line)
        self.unrecorded: list[str] = []  # what was not recorded, for the pipeline's message

    def write(self, what: str, call: Callable[[], object]) -> bool:
        """Do ``call`` (retried), or note ``what`` as not recorded; False once anything failed."""
        if self.error is None:
            try:
                retry(call, self.delays_s)
                return True
            except Exception as exc:  # noqa: BLE001 - reported to the pipeline in one line
                self.error = one_line(exc)
        self.unrecorded.append(what)
        return False

    def answer(self, **extra: Any) -> dict[str, Any]:
        if self.error is None:
            return {"ok": True, **extra}
        return {"ok": False, "error": self.error, "attempts": len(self.delays_s) + 1, "unrecorded": self.unrecorded,
                **extra}


def _start(client: MlflowClient, experiment_id: str, msg: dict[str, Any], rec: _Recorder) -> tuple[str, str] | None:
    """Create the run with its tags and params; its id and artifact URI (None if the store refused)."""
    created: list[Any] = []
    if not rec.write("the whole run (it was never created)", lambda: created.append(
            client.create_run(experiment_id, start_time=msg["start_time"], run_name=msg["run_name"],
                              tags=msg["tags"]))):
        return None
    from mlflow.entities import Param

    run_id, artifact_uri = created[0].info.run_id, created[0].info.artifact_uri
    for chunk in _batches([Param(k, v) for k, v in msg["params"].items()]):
        rec.write(_plural(len(chunk), "param"), partial(client.log_batch, run_id, params=chunk))
    return run_id, artifact_uri


def _end(client: MlflowClient, run_id: str, artifact_uri: str, msg: dict[str, Any], rec: _Recorder) -> None:
    """Log the metrics, tags and artifacts and end the run, each part retried; what failed is in ``rec``."""
    from mlflow.entities import Metric, RunTag
    from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

    metrics = [Metric(k, v, msg["stamp"], 0) for k, v in msg["metrics"].items()]
    tags = [RunTag(k, v) for k, v in msg["tags"].items()]
    for chunk in _batches(metrics):
        rec.write(_plural(len(chunk), "metric"), partial(client.log_batch, run_id, metrics=chunk))
    for chunk in _batches(tags):
        rec.write(_plural(len(chunk), "tag"), partial(client.log_batch, run_id, tags=chunk))
    repo = get_artifact_repository(artifact_uri)  # files go straight to the artifact store: no query per file
    files = [(str(path), sub) for path, sub in msg["artifacts"]]
    artifact_error = None  # the run is still ended when only the artifact store fails
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in msg.get("texts", []):
            local = Path(tmp) / name
            local.parent.mkdir(parents=True, exist_ok=True)
            local.write_text(text)
            sub = Path(name).parent.as_posix()
            files.append((str(local), None if sub == "." else sub))
        for i, (path, sub) in enumerate(files):
            error = _log_file(repo, path, sub, rec.delays_s)
            if error is not None:  # the store refuses this file after its retries: the rest are not tried
                rec.unrecorded.append(f"{_plural(len(files) - i, 'artifact')} ({Path(path).name}, ...)")
                artifact_error = f"artifact store {artifact_uri}: {error}"
                break
    rec.write("the run's end (it stays RUNNING until a later run marks it KILLED)",
              lambda: client.set_terminated(run_id, msg["status"], end_time=msg["end_time"]))
    if artifact_error is not None:
        rec.error = rec.error or artifact_error


def _log_file(repo: Any, path: str, sub: str | None, delays_s: Sequence[float]) -> str | None:
    """Copy one file into the artifact store (retried); the failure in one line, or None."""
    try:
        retry(lambda: repo.log_artifact(path, sub), delays_s)
    except Exception as exc:  # noqa: BLE001 - counted in the answer
        return one_line(exc)
    return None


def _transient(exc: BaseException) -> bool:
    """A store that is busy now (SQLite locked by another writer), as opposed to one that cannot be opened."""
    return any(w in str(exc).lower() for w in ("database is locked", "database table is locked", "busy"))


def serve() -> None:
    """The helper process: import MLflow at once, then open the store it is told, then start, log and end one run.

    On opening it ends the runs left ``RUNNING`` by processes that no longer run (:func:`end_stale_runs`).
    """
    # A short-lived process whose imports are nearly all it does: they run faster without the collector.
    gc.disable()
    import mlflow.tracking  # noqa: F401  (the slow import, done before the pipeline asks)

    first = sys.stdin.readline()
    if not first:
        return  # the run does not track
    opening = json.loads(first)
    uri, experiment = opening["uri"], opening["experiment"]
    delays, busy_ms = retry_schedule(float(opening.get("lock_timeout_s", 60.0)))
    cap_busy_timeout(busy_ms)
    try:
        client, experiment_id = _open_retrying(uri, experiment, delays)
    except TrackingError as exc:
        print(json.dumps({"ok": False, "error": str(exc)}), flush=True)
        return
    try:
        ended = end_stale_runs(client, experiment_id)
    except Exception as exc:  # noqa: BLE001 - a stale run left as it is must not stop this one
        ended = [f"(not checked: {one_line(exc)})"]
    print(json.dumps({"ok": True, "ended": ended}), flush=True)
    started: tuple[str, str] | None = None
    for line in sys.stdin:
        msg = json.loads(line)
        rec = _Recorder(client, delays)
        try:
            if msg["cmd"] == "start":
                started = _start(client, experiment_id, msg, rec)
                print(json.dumps(rec.answer(run_id=started[0] if started else None)), flush=True)
                if started is None:
                    return
            elif msg["cmd"] == "end":
                assert started is not None  # the pipeline asks to end the run only once it has started
                _end(client, *started, msg, rec)
                print(json.dumps(rec.answer()), flush=True)
                # Every call above has committed to the store; MLflow's and SQLAlchemy's exit handlers only
                # tidy up, and the pipeline would wait for them.
                os._exit(0)
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the pipeline in one line
            print(json.dumps({"ok": False, "error": one_line(exc), "unrecorded": rec.unrecorded}), flush=True)
            return


def _open_retrying(uri: str, experiment: str, delays_s: Sequence[float]) -> tuple[MlflowClient, str]:
    """:func:`open_client`, tried again while the store is busy (a URI that cannot be opened fails at once)."""
    for delay in delays_s:
        try:
            return open_client(uri, experiment)
        except TrackingError as exc:
            if not _transient(exc):
                raise
            time.sleep(delay)
    return open_client(uri, experiment)


if __name__ == "__main__":
    serve()
