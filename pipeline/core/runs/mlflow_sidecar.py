"""MLflow in a helper process (the pipeline's experiment tracking, :mod:`pipeline.core.runs.tracking`).

MLflow's import takes seconds. The command line starts this process
first thing (:func:`prefetch`), so the import runs on the other core while the
pipeline starts, composes its config and works; the pipeline talks to it with
one JSON line per request and per answer over its stdin and stdout. This
module imports nothing of the pipeline, so the process starts light.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from pipeline.core.io.locks import exclusive_lock
from pipeline.core.vocabulary.errors import TrackingError

if TYPE_CHECKING:
    from mlflow.tracking import MlflowClient

_PREFETCHED: Sidecar | None = None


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
    """An MLflow client on ``uri`` and the id of ``experiment`` (created if new); TrackingError if it fails."""
    with _store_lock(uri):
        return _open_client(uri, experiment)


def _open_client(uri: str, experiment: str) -> tuple[MlflowClient, str]:
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")  # an unreachable server fails at once
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    try:
        from mlflow.exceptions import MlflowException
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=uri)
        exp = client.get_experiment_by_name(experiment)
        if exp is not None:
            return client, exp.experiment_id
        location = None
        if uri.startswith("sqlite:///"):
            location = (Path(uri[len("sqlite:///"):]).parent / "mlartifacts" / experiment).resolve().as_uri()
        try:
            return client, client.create_experiment(experiment, artifact_location=location)
        except MlflowException:  # another sweep job created it meanwhile
            exp = client.get_experiment_by_name(experiment)
            if exp is None:
                raise
            return client, exp.experiment_id
    except Exception as exc:  # noqa: BLE001 - any failure to open the store is reported in one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        raise TrackingError(f"tracking.uri={uri}: cannot open the MLflow store ({type(exc).__name__}: {first}); "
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

    def open(self, uri: str, experiment: str) -> None:
        """Tell the process which store to open (it answers ``ready`` once it has)."""
        self.send({"uri": uri, "experiment": experiment})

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


def serve() -> None:
    """The helper process: import MLflow at once, then open the store it is told, then start, log and end one run."""
    # A short-lived process whose imports are nearly all it does: they run faster without the collector.
    gc.disable()
    import mlflow.tracking  # noqa: F401  (the slow import, done before the pipeline asks)
    from mlflow.entities import Metric, Param, RunTag

    first = sys.stdin.readline()
    if not first:
        return  # the run does not track
    opening = json.loads(first)
    uri, experiment = opening["uri"], opening["experiment"]
    try:
        client, experiment_id = open_client(uri, experiment)
    except TrackingError as exc:
        print(json.dumps({"ok": False, "error": str(exc)}), flush=True)
        return
    print(json.dumps({"ok": True}), flush=True)
    run_id: str | None = None
    for line in sys.stdin:
        msg = json.loads(line)
        try:
            if msg["cmd"] == "start":
                run = client.create_run(experiment_id, run_name=msg["run_name"], tags=msg["tags"])
                run_id = run.info.run_id
                client.log_batch(run_id, params=[Param(k, str(v)[:6000]) for k, v in msg["params"].items()])
                print(json.dumps({"ok": True, "run_id": run_id}), flush=True)
            elif msg["cmd"] == "end":
                assert run_id is not None  # the pipeline asks to end the run only once it has started
                errors = []
                try:
                    client.log_batch(run_id, metrics=[Metric(k, v, msg["stamp"], 0) for k, v in msg["metrics"].items()],
                                     tags=[RunTag(k, v) for k, v in msg["tags"].items()])
                    for path, sub in msg["artifacts"]:
                        client.log_artifact(run_id, path, sub)
                except Exception as exc:  # noqa: BLE001 - reported, and the run is still ended
                    errors.append(str(exc))
                client.set_terminated(run_id, msg["status"])
                print(json.dumps({"ok": not errors, "error": "; ".join(errors)}), flush=True)
                # Every call above has committed to the store; MLflow's and SQLAlchemy's exit handlers only
                # tidy up, and the pipeline would wait for them.
                os._exit(0)
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the pipeline in one line
            print(json.dumps({"ok": False, "error": f"{type(exc).__name__}: {exc}"}), flush=True)
            return


if __name__ == "__main__":
    serve()
