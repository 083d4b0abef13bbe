"""Benchmark: generate and write the full default synthetic dataset.

Prints wall time and peak resident memory (this process and its joblib
workers) to generate and write 33 subjects x 30 tasks x 3 repetitions, next
to the targets (under 60 s and under 4 GiB on a 2-core machine).

Usage: python benchmarks/bench_synth.py [--n-jobs N] [--json PATH] [--keep DIR]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from _common import PeakMemory, print_table, timer, write_json

from pipeline.config import compose_config

REPO = Path(__file__).resolve().parents[1]

TARGET_S = 60.0
TARGET_GIB = 4.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n-jobs", type=int, default=-1, help="joblib workers (-1: all cores)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    parser.add_argument("--keep", default=None, help="generate into this folder and keep it")
    args = parser.parse_args()

    from pipeline import runner
    from pipeline.config import resolve_config
    from pipeline.core.runs.context import RunContext
    from pipeline.stages.synth.writer import write_dataset

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-synth-"))
    cfg = resolve_config(compose_config([f"paths.root={REPO}", f"paths.raw={work / 'raw'}",
                                         f"compute.n_jobs={args.n_jobs}"]))
    # The dataset's keyed folder, written as the stage writes it: into a temporary folder renamed into place.
    out = runner.stage_outputs(cfg, RunContext.from_config(cfg, work / "run"), ["synth"])["synth"]
    raw_dir = out.folder
    if raw_dir.exists():
        shutil.rmtree(raw_dir)
    try:
        with PeakMemory() as memory:
            start = timer()
            with out.writing() as tmp:
                manifest = write_dataset(cfg, tmp)
            elapsed = timer() - start
        size = sum(p.stat().st_size for p in raw_dir.rglob("*") if p.is_file())
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    peak_gib = memory.peak_bytes / 2**30
    rows = [
        {"figure": "wall time (s)", "measured": elapsed, "target": f"< {TARGET_S:g}", "met": elapsed < TARGET_S},
        {"figure": "peak memory (GiB)", "measured": peak_gib, "target": f"< {TARGET_GIB:g}",
         "met": peak_gib < TARGET_GIB},
        {"figure": "trials", "measured": manifest["n_trials"], "target": "2970", "met": manifest["n_trials"] == 2970},
        {"figure": "frames", "measured": manifest["n_frames"], "target": "~1.5 M", "met": ""},
        {"figure": "frames per second", "measured": manifest["n_frames"] / elapsed, "target": "", "met": ""},
        {"figure": "dataset size on disk (MiB)", "measured": size / 2**20, "target": "", "met": ""},
    ]
    title = f"bench_synth: full default dataset, n_jobs={args.n_jobs}"
    print_table(title, rows)
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_synth", markdown_table(title, rows), skip=args.no_readme)
    write_json(args.json, {
        "wall_time_s": elapsed, "peak_memory_gib": peak_gib, "n_trials": manifest["n_trials"],
        "n_frames": manifest["n_frames"], "size_mib": size / 2**20, "n_jobs": args.n_jobs,
        "targets": {"wall_time_s": TARGET_S, "peak_memory_gib": TARGET_GIB},
    })


if __name__ == "__main__":
    main()
