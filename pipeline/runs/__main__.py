"""Runs: ``python -m pipeline.runs compare <multirun folder | run folder | experiment> [--json PATH]``, ``ui``.

Prints the jobs side by side as Markdown (the overrides that differ, then each
stage's headline metrics) and with ``--json PATH`` writes one row per job:
``{"job", "overrides", "outputs" (stage -> key), "metrics"}``. A folder is read
from its jobs' ``outputs.json`` and ``.hydra/overrides.yaml`` (metrics
recomputed from the outputs; no MLflow needed); any other name is an MLflow
experiment in ``--uri`` (default: the store under ``outputs/``). An unknown run
prints one line and exits 2.

``python -m pipeline.runs verify [FOLDER ...]`` checks every stage output under
the folders (default: ``paths.raw`` and ``paths.processed`` of the config's
defaults, ``data/raw`` and ``data/processed``) against its ``output.json`` and
manifests, bytes included, lists each damaged one with what is wrong, and
exits 1 if any is. ``python -m pipeline.runs gc [FOLDER ...] [--runs DIR]
[--yes]`` lists what can be removed, with the bytes it frees: outputs no alias
and no run folder under ``--runs`` (default ``outputs``) refers to, stamped
copies of recordings, temporaries of dead runs and partial per-subject results;
``--yes`` removes them. Run ``gc --yes`` when no pipeline run is going (a live
run's partial results are not told from a dead one's).

``python -m pipeline.runs ui [--port 5000] [--uri URI]`` starts the MLflow UI
on the project's store, bound to 127.0.0.1, and prints its URL
(:mod:`pipeline.runs.ui`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.config import PathsConfig
from pipeline.core.runs import housekeeping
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


def _store_folders(folders: list[str]) -> list[Path]:
    """The folders named, or the configured defaults (``paths.raw``, ``paths.processed``) under the current one."""
    if folders:
        return [Path(f) for f in folders]
    paths = PathsConfig()
    return [Path(paths.raw), Path(paths.processed)]


def _size(n_bytes: int) -> str:
    """Bytes as ``812 B``, ``3.4 MiB``, ``1.2 GiB``."""
    if n_bytes < 1024:
        return f"{n_bytes} B"
    size = n_bytes / 1024
    for unit in ("KiB", "MiB"):
        if size < 1024:
            return f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:.1f} GiB"


def verify_command(folders: list[str]) -> int:
    """``verify``: print each damaged output and what is wrong; 1 if any, else 0."""
    roots = _store_folders(folders)
    missing = [str(r) for r in roots if not r.is_dir()]
    if missing and len(missing) == len(roots):
        print(f"error: no such folder {', '.join(missing)}", file=sys.stderr)
        return 2
    checked = sum(1 for r in roots for _ in housekeeping.key_folders(r))
    damaged = housekeeping.verify(roots)
    for folder, problems in damaged.items():
        print(f"DAMAGED {folder}")
        for problem in problems:
            print(f"  {problem}")
    print(f"{checked} output(s) checked under {', '.join(str(r) for r in roots)}: "
          + (f"{len(damaged)} damaged (a run of their stage with the same settings recomputes them)"
             if damaged else "all whole"))
    return 1 if damaged else 0


def gc_command(folders: list[str], runs: list[str], yes: bool) -> int:
    """``gc``: list (and with ``yes`` remove) what nothing refers to, with the bytes freed."""
    roots = _store_folders(folders)
    run_roots = [Path(r) for r in runs] if runs else [Path("outputs")]
    items = housekeeping.garbage(roots, run_roots)
    for item in items:
        print(f"{_size(item.bytes):>10}  {item.kind:<20} {item.path}")
    total = sum(item.bytes for item in items)
    if not items:
        print("nothing to remove")
    elif yes:
        housekeeping.remove(items)
        print(f"removed {len(items)} item(s), freed {_size(total)}")
    else:
        print(f"{len(items)} item(s), {_size(total)} to free; rerun with --yes to remove them")
    return 0


def add_ui(sub: argparse._SubParsersAction) -> None:
    """The ``ui`` subcommand's arguments."""
    ui = sub.add_parser("ui", help="start the MLflow UI on the project's store (127.0.0.1) and print its URL")
    ui.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port to serve on (default {DEFAULT_PORT})")
    ui.add_argument("--uri", help="MLflow tracking URI (default: sqlite:///<cwd>/outputs/mlflow.db)")
    ui.add_argument("--experiment", default="pipeline",
                    help="the experiment whose runs the printed URL opens (default: pipeline, tracking.experiment's)")


def ui(args: argparse.Namespace) -> int:
    """``ui``: serve the MLflow UI until stopped; 2 with one line when there is no store."""
    try:
        return serve_ui(args.uri or default_uri("."), args.port, experiment=args.experiment)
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
    ver = sub.add_parser("verify", help="check every stage output against its checksums; exit 1 if one is damaged")
    ver.add_argument("folders", nargs="*", metavar="FOLDER",
                     help="folders of stage outputs (default: data/raw and data/processed)")
    gc = sub.add_parser("gc", help="list (--yes: remove) outputs nothing refers to, stamped copies, leftovers")
    gc.add_argument("folders", nargs="*", metavar="FOLDER",
                    help="folders of stage outputs (default: data/raw and data/processed)")
    gc.add_argument("--runs", action="append", default=[], metavar="DIR",
                    help="folder of run folders whose outputs.json keep outputs (default: outputs; repeatable)")
    gc.add_argument("--yes", action="store_true", help="remove what is listed")
    add_ui(sub)
    args = parser.parse_args(argv)
    if args.command == "ui":
        return ui(args)
    if args.command == "verify":
        return verify_command(args.folders)
    if args.command == "gc":
        return gc_command(args.folders, args.runs, args.yes)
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
