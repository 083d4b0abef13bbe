"""Runs: ``python -m pipeline.runs compare <multirun folder | run folder | experiment> [--json PATH]``, ``ui``.

Prints the jobs side by side as Markdown (the overrides that differ, then each
stage's headline metrics) and with ``--json PATH`` writes one row per job:
``{"job", "overrides", "outputs" (stage -> key), "metrics"}``. A folder is read
from its jobs' ``outputs.json`` and ``.hydra/overrides.yaml`` (metrics
recomputed from the outputs; no MLflow needed); any other name is an MLflow
experiment in ``--uri`` (default: the store under ``outputs/``). An unknown run
prints one line and exits 2.

``python -m pipeline.runs ui [--port 5000] [--uri URI]`` starts the MLflow UI
on the project's store, bound to 127.0.0.1, and prints its URL
(:mod:`pipeline.runs.ui`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.core.runs.tracking import default_uri
from pipeline.core.vocabulary.errors import PipelineError
from pipeline.runs import job_folders, markdown, rows_from_experiment, rows_from_folder
from pipeline.runs.ui import DEFAULT_PORT, serve_ui


def compare(target: str, uri: str | None) -> list[dict]:
    """The rows of ``target``: a folder if it is one (or looks like a path), else an experiment name."""
    path = Path(target)
    looks_like_path = "/" in target or target.startswith(".")
    if path.is_dir() and (looks_like_path or job_folders(path)):
        return rows_from_folder(path)
    if looks_like_path:
        raise PipelineError(f"unknown run {target!r}: no such folder")
    # A bare name is an experiment (even beside a folder of that name).
    return rows_from_experiment(uri or default_uri("."), target)


def add_ui(sub: argparse._SubParsersAction) -> None:
    """The ``ui`` subcommand's arguments."""
    ui = sub.add_parser("ui", help="start the MLflow UI on the project's store (127.0.0.1) and print its URL")
    ui.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port to serve on (default {DEFAULT_PORT})")
    ui.add_argument("--uri", help="MLflow tracking URI (default: sqlite:///<cwd>/outputs/mlflow.db)")


def ui(args: argparse.Namespace) -> int:
    """``ui``: serve the MLflow UI until stopped; 2 with one line when there is no store."""
    try:
        return serve_ui(args.uri or default_uri("."), args.port)
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); returns the exit code (2: unknown run)."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.runs", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cmp = sub.add_parser("compare", help="the jobs of a sweep (or the runs of an experiment) side by side")
    cmp.add_argument("target", help="multirun folder, run folder, or MLflow experiment name")
    cmp.add_argument("--json", dest="json_path", help="write the rows (overrides, outputs, metrics) to this file")
    cmp.add_argument("--uri", help="MLflow tracking URI for an experiment (default: sqlite:///<cwd>/outputs/mlflow.db)")
    add_ui(sub)
    args = parser.parse_args(argv)
    if args.command == "ui":
        return ui(args)
    try:
        rows = compare(args.target, args.uri)
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(rows))
    if args.json_path:
        Path(args.json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_path).write_text(json.dumps(rows, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
