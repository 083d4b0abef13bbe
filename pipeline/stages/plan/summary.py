"""Gather the plan results of a sweep: ``python -m pipeline.stages.plan.summary <multirun dir>``.

``python -m pipeline -m +stage=plan plan.task=T1,T2,T3,T4 plan.obstacles=0,1,2``
runs twelve jobs (joblib launcher), each writing ``<job>/plan/results.parquet``
and ``trajectories.parquet`` (the contract :mod:`pipeline.core.artifacts.plan`).
This command concatenates every job's tables into ``<multirun dir>/plan_summary/``
(``results.parquet``, ``trajectories.parquet``, ``report.md`` with Tables 3
and 4, PNGs) and prints Table 3; a scenario and variant planned by more than
one job keeps the last job's row. Without an argument it takes the newest
folder under ``outputs/multirun/``. For every stage's metrics against the jobs'
overrides (not only plan's), use ``python -m pipeline.runs compare <multirun dir>``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from pipeline.core.artifacts.plan import (
    PLAN_FOLDER,
    RESULTS_FILE,
    TRAJECTORIES_SCHEMA,
    PlanResult,
    read_results,
    read_trajectories,
    trajectories_path,
    trajectories_table,
    write_results,
    write_trajectories,
)
from pipeline.stages.plan.figures import write_figures
from pipeline.stages.plan.report import table3, write_report
from pipeline.stages.plan.scenarios import load_scenarios


def gather(sweep_dir: Path) -> tuple[list[PlanResult], pd.DataFrame, list[Path]]:
    """The results (one per scenario and variant, sorted) and trajectories of every job under ``sweep_dir``.

    Returns the records, the concatenated trajectories and the job folders read.
    """
    folders = sorted(p.parent for p in sweep_dir.rglob(f"{PLAN_FOLDER}/{RESULTS_FILE}")
                     if "plan_summary" not in p.parts)
    by_key: dict[tuple, PlanResult] = {}
    trajs = []
    for folder in folders:
        for r in read_results(folder):
            by_key[r.key] = r  # the last job's row wins
        if trajectories_path(folder).exists():
            trajs.append(read_trajectories(folder))
    tr = pd.concat(trajs, ignore_index=True) if trajs else pd.DataFrame(columns=TRAJECTORIES_SCHEMA.names)
    return [by_key[k] for k in sorted(by_key)], tr, folders


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); returns the exit code (2: no sweep folder)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", nargs="?", help="multirun folder (default: newest under outputs/multirun)")
    parser.add_argument("--scenarios", default="conf/plan/paper.yaml", help="scenario file with the paper's values")
    parser.add_argument("--no-figures", action="store_true")
    args = parser.parse_args(argv)
    if args.sweep_dir:
        sweep = Path(args.sweep_dir)
    else:
        runs = sorted(p for p in Path("outputs/multirun").glob("*/*") if p.is_dir())
        if not runs:
            print("no sweep folder under outputs/multirun; pass one", file=sys.stderr)
            return 2
        sweep = runs[-1]
    records, tr, files = gather(sweep)
    if not files:
        print(f"no {PLAN_FOLDER}/{RESULTS_FILE} under {sweep}", file=sys.stderr)
        return 2
    out = sweep / "plan_summary"
    res = write_results(records, out).to_pandas()
    if len(tr):
        write_trajectories(trajectories_table([tr]), out)
    paper = load_scenarios(args.scenarios).paper
    figures = [] if args.no_figures else write_figures(out, tr)
    report = write_report(out, res, paper, figures=figures, basis_label=f"sweep {sweep}")
    print(f"{len(files)} job(s), {len(res)} row(s) -> {report}")
    for (placement, variant), _ in res.groupby(["placement", "variant"]):
        print(f"\nTable 3 ({placement}, {variant}): ours (paper)\n" + table3(res, paper, placement, variant))
    return 0


if __name__ == "__main__":
    sys.exit(main())
