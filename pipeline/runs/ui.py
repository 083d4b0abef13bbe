"""The MLflow UI on the project's store: ``python -m pipeline.runs ui [--port N] [--uri URI]``.

It runs ``mlflow ui`` on the store the runs go to (by default
``sqlite:///<cwd>/outputs/mlflow.db``), bound to 127.0.0.1 only (the UI can
change and delete runs, so it is not offered to the network), and prints the
URL to open. The experiment opens on its runs table: the pipeline tags it for
model development (:data:`pipeline.core.runs.mlflow_sidecar.EXPERIMENT_KIND`),
and the URL printed names the experiment with ``workflowType=machine_learning``,
because MLflow 3's UI picks its GenAI or model-training view from that URL
parameter (or the browser's last choice, GenAI by default) before it reads the
experiment's kind.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from pipeline.core.vocabulary.errors import TrackingError

HOST = "127.0.0.1"
DEFAULT_PORT = 5000


def ui_command(uri: str, port: int = DEFAULT_PORT) -> list[str]:
    """The command that serves the MLflow UI on ``uri`` at ``http://127.0.0.1:<port>`` (one worker)."""
    return [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri, "--host", HOST, "--port", str(port),
            "--workers", "1"]


def ui_url(port: int = DEFAULT_PORT) -> str:
    """Where the UI of :func:`ui_command` answers."""
    return f"http://{HOST}:{port}"


def experiment_id(uri: str, name: str) -> str | None:
    """The id of experiment ``name`` in a SQLite store (read with sqlite3, no MLflow import); None if not found."""
    if not uri.startswith("sqlite:///"):
        return None
    try:
        with sqlite3.connect(f"file:{uri[len('sqlite:///'):]}?mode=ro", uri=True) as db:
            row = db.execute("SELECT experiment_id FROM experiments WHERE name = ?", (name,)).fetchone()
    except sqlite3.Error:
        return None
    return str(row[0]) if row else None


def experiment_url(uri: str, name: str, port: int = DEFAULT_PORT) -> str:
    """The URL that opens experiment ``name`` on its runs table (the UI's root where the store has no such one)."""
    found = experiment_id(uri, name)
    if found is None:
        return ui_url(port)
    return f"{ui_url(port)}/#/experiments/{found}?workflowType=machine_learning"


def serve_ui(uri: str, port: int = DEFAULT_PORT, run: Callable[[list[str]], int] | None = None,
             experiment: str = "pipeline") -> int:
    """Print the URL (of ``experiment``'s runs, :func:`experiment_url`), then run the UI until it is stopped
    (Ctrl-C); its exit code.

    ``run`` runs the command (default :func:`subprocess.call`).

    Raises
    ------
    TrackingError
        A SQLite store that does not exist yet (no run was tracked there), or a port out of range.
    """
    if not 1 <= port <= 65535:
        raise TrackingError(f"--port {port}: must be in 1-65535")
    if uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).exists():
        raise TrackingError(f"no MLflow store at {uri}: run the pipeline first, or pass --uri")
    print(f"MLflow UI on {experiment_url(uri, experiment, port)} (store {uri}); Ctrl-C stops it", flush=True)
    try:
        return (run or subprocess.call)(ui_command(uri, port))
    except KeyboardInterrupt:
        return 0
