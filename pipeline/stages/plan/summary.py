"""Gather the plan results of a sweep: ``python -m pipeline.stages.plan.summary <multirun dir>``.

``python -m pipeline -m +stage=plan plan.task=T1,T2,T3,T4 plan.obstacles=0,1,2``
runs twelve jobs (joblib launcher), each writing ``<job>/plan/results.parquet``
and ``trajectories.parquet``. This command concatenates every job's tables
into ``<multirun dir>/plan_summary/`` (``results.parquet``,
``trajectories.parquet``, ``report.md`` with Tables 3 and 4, PNGs) and prints
Table 3. Without an argument it takes the newest folder under
``outputs/multirun/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.io import write_table
from pipeline.stages.plan.experiment import RESULTS_SCHEMA, TRAJECTORIES_SCHEMA
from pipeline.stages.plan.report import table3, write_report
from pipeline.stages.plan.scenarios import load_scenarios


def gather(sweep_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame, list[Path]]:
    """Concatenate the results and trajectories of every job under ``sweep_dir``."""
    files = sorted(p for p in sweep_dir.rglob("plan/results.parquet") if "plan_summary" not in p.parts)
    results, trajs = [], []
    for f in files:
        results.append(pq.read_table(f).to_pandas())
        t = f.with_name("trajectories.parquet")
        if t.exists():
            trajs.append(pq.read_table(t).to_pandas())
    res = pd.concat(results, ignore_index=True) if results else pd.DataFrame(columns=RESULTS_SCHEMA.names)
    tr = pd.concat(trajs, ignore_index=True) if trajs else pd.DataFrame(columns=TRAJECTORIES_SCHEMA.names)
    keys = ["task", "n_obstacles", "placement", "variant"]
    res = res.drop_duplicates(subset=keys, keep="last").sort_values(keys).reset_index(drop=True)
    return res, tr, files


def main(argv: list[str] | None = None) -> int:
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
    res, tr, files = gather(sweep)
    if not files:
        print(f"no plan/results.parquet under {sweep}", file=sys.stderr)
        return 2
    out = sweep / "plan_summary"
    write_table(pa.Table.from_pandas(res, schema=RESULTS_SCHEMA, preserve_index=False), out / "results.parquet")
    if len(tr):
        write_table(pa.Table.from_pandas(tr, schema=TRAJECTORIES_SCHEMA, preserve_index=False), out / "trajectories.parquet")
    paper = load_scenarios(args.scenarios).paper
    report = write_report(out, res, tr, paper, figures=not args.no_figures, basis_label=f"sweep {sweep}")
    print(f"{len(files)} job(s), {len(res)} row(s) -> {report}")
    for (placement, variant), _ in res.groupby(["placement", "variant"]):
        print(f"\nTable 3 ({placement}, {variant}): ours (paper)\n" + table3(res, paper, placement, variant))
    return 0


if __name__ == "__main__":
    sys.exit(main())
