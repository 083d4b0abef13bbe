"""``python -m pipeline.markerset check DIR --markerset FILE`` and ``python -m pipeline.markerset template FILE``.

``check`` is a dry run of the recorded-data import of ``DIR`` read through the
marker-set file ``FILE`` (a path, or the name of a shipped set in
``conf/markerset/``): it prints, as Markdown, the files matched per subject,
task and rep, the files ignored and why, every role's markers found or missing
in every file, each marker's visible share per file, the lab-axis check of
every subject and the selection the import would make. ``--subjects``,
``--tasks`` (task ids) and ``--reps`` are the selection's filters (default:
every subject and task matched, the highest rep; the combinations without a
recording are listed), ``--trial S,T,R`` (repeated) names exact trials as
``dataset.trials`` does. Nothing is imported or written except ``--json
PATH``. Exit code 0 if the import would run, 1 with the import's own message if
it would stop, 2 with one line if the marker-set file cannot be loaded.

``template`` writes a marker-set skeleton from one recording's labels (any
format the importer reads) to ``-o OUT`` or standard output: every key of the
schema with a comment saying what to fill in, guesses where the labels follow
a known protocol (each marked ``GUESS``), ``~`` where nothing was guessed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.config.dataset import PostureConfig
from pipeline.core.markers.markerset import load_markerset, markerset_path
from pipeline.core.vocabulary.errors import PipelineError
from pipeline.markerset.check import dry_run, report
from pipeline.markerset.template import template_text
from pipeline.stages.synth.formats import read_labels


def _ids(text: str) -> list[int]:
    """``1,2,5-7`` -> [1, 2, 5, 6, 7]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            first, _, last = part.strip().partition("-")
            out += list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give ids as 1,2,5-7") from None
    return out


def _trial(text: str) -> tuple[int, int, int]:
    """``1,9,2`` -> (1, 9, 2): subject, task id, rep."""
    try:
        subject, task, rep = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a trial as SUBJECT,TASK,REP, e.g. 1,9,2") from None
    return subject, task, rep


def _check(args: argparse.Namespace) -> int:
    mset = load_markerset(markerset_path(args.markerset, Path.cwd()))
    posture = PostureConfig(max_tilt_deg=args.max_tilt_deg, window_s=args.window_s, max_speed_mm_s=args.max_speed)
    run = dry_run(Path(args.folder), mset, args.subjects, args.tasks, args.reps, posture, args.trials)
    print(report(run), end="")
    if args.json_path:
        Path(args.json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_path).write_text(json.dumps(run.to_dict(), indent=2) + "\n")
    if not run.ok:
        print(f"error: {run.error}", file=sys.stderr)
        return 1
    return 0


def _template(args: argparse.Namespace) -> int:
    path = Path(args.recording)
    if not path.is_file():
        raise PipelineError(f"{path}: no such recording")
    text = template_text(read_labels(path), path)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text, end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.markerset", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    chk = sub.add_parser("check", help="dry run of the import of a folder: what matches, what is missing")
    chk.add_argument("folder", help="the recordings' folder (dataset.recorded_dir)")
    chk.add_argument("--markerset", required=True, help="marker-set file, or a shipped set's name (dataset.markerset)")
    chk.add_argument("--subjects", type=_ids, help="dataset.subjects, e.g. 1,2,5-7 (default: every subject found)")
    chk.add_argument("--tasks", type=_ids, help="dataset.tasks as paper task ids (default: every task found)")
    chk.add_argument("--reps", type=int, help="dataset.reps (default: the highest rep found)")
    chk.add_argument("--trial", dest="trials", type=_trial, action="append",
                     help="dataset.trials: import exactly this trial, SUBJECT,TASK,REP (repeat for more)")
    defaults = PostureConfig()
    chk.add_argument("--max-tilt-deg", type=float, default=defaults.max_tilt_deg,
                     help="dataset.posture.max_tilt_deg (default %(default)s)")
    chk.add_argument("--window-s", type=float, default=defaults.window_s,
                     help="dataset.posture.window_s (default %(default)s)")
    chk.add_argument("--max-speed", type=float, default=defaults.max_speed_mm_s,
                     help="dataset.posture.max_speed_mm_s (default %(default)s)")
    chk.add_argument("--json", dest="json_path", help="also write the findings to this JSON file")
    tpl = sub.add_parser("template", help="a marker-set skeleton from one recording's labels")
    tpl.add_argument("recording", help="a C3D, TRC, Vicon CSV or wide CSV recording")
    tpl.add_argument("-o", "--out", help="write the skeleton here (default: standard output)")
    args = parser.parse_args(argv)
    try:
        return _check(args) if args.command == "check" else _template(args)
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
