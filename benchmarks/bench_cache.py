"""Benchmark: the stage cache on the default dataset.

Runs ``python -m pipeline +stage=all`` four times in one fresh data folder, as
a user would, and prints each run's wall time and what every stage did
(computed or cached, from the run's ``outputs.json``), beside the targets:

1. cold: nothing computed yet (the synthetic dataset is generated too);
2. warm: the same command again (target: <= 5 s);
3. one ``plan.*`` change (``plan.rho``): only plan reruns (target: about plan's cold time);
4. one ``fpca.*`` change (``fpca.n_components``): fpca and plan rerun (target: about their cold times).

Each stage's own time comes from the run log (``stage <name> done in ...``).

Usage: python benchmarks/bench_cache.py [--json PATH] [--keep DIR] [--small]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
STAGES = ("synth", "calibrate", "identify", "normalize", "fpca", "plan", "evaluate")
WARM_TARGET_S = 5.0
DONE = re.compile(r"stage (\w+) done in ([0-9.]+) s")


def run(work: Path, name: str, extra: list[str], base: list[str]) -> dict:
    run_dir = work / "runs" / re.sub(r"[^A-Za-z0-9_-]", "-", name)
    cmd = [sys.executable, "-m", "pipeline", "+stage=all", f"paths.raw={work / 'raw'}",
           f"paths.processed={work / 'processed'}", f"hydra.run.dir={run_dir}", *base, *extra]
    start = timer()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    seconds = timer() - start
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed:\n{proc.stderr[-3000:]}")
    log = (run_dir / "pipeline.log").read_text()
    stage_s = {m.group(1): float(m.group(2)) for m in DONE.finditer(log)}
    outputs = json.loads((run_dir / "outputs.json").read_text())
    status = {s: outputs.get(s, {}).get("status", "-") for s in STAGES}  # synth's raw dataset is keyed too
    return {"run": name, "wall_s": seconds, "stage_s": stage_s, "status": status}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    parser.add_argument("--keep", default=None, help="work in this folder and keep it")
    parser.add_argument("--small", action="store_true", help="3 subjects x 3 tasks x 2 reps (a quick check)")
    args = parser.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-cache-"))
    base = ["rerun=off"]
    if args.small:
        base += ["dataset.name=small", "dataset.subjects=3", "dataset.tasks=[1,6,12]", "dataset.reps=2"]
    try:
        runs = [
            run(work, "cold", [], base),
            run(work, "warm", [], base),
            run(work, "plan.rho=0.2", ["plan.rho=0.2"], base),
            run(work, "fpca.n_components=6", ["fpca.n_components=6"], base),
        ]
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    cold = runs[0]["stage_s"]
    rows = []
    for r in runs:
        redone = [s for s in STAGES[1:] if r["status"][s] == "computed"]
        expected = sum(cold.get(s, 0.0) for s in redone)
        target = f"<= {WARM_TARGET_S:.0f} s" if r["run"] == "warm" else (
            "" if r["run"] == "cold" else f"~ {expected:.1f} s (cold time of {', '.join(redone) or 'nothing'})")
        rows.append({"run": r["run"], "wall s": r["wall_s"],
                     "stages computed": ", ".join(redone) or "none",
                     "stage s (sum)": sum(r["stage_s"].get(s, 0.0) for s in redone), "target": target})
    title = "+stage=all, one data folder, run after run" + (
        " (small dataset)" if args.small else " (default dataset)")
    per_stage = [{s: cold.get(s, 0.0) for s in STAGES}]
    print_table(title, rows)
    print_table("cold run, per stage (s)", per_stage)
    warm = runs[1]["wall_s"]
    verdict = (f"warm run {warm:.1f} s (target <= {WARM_TARGET_S:.0f} s): "
               f"{'met' if warm <= WARM_TARGET_S else 'NOT met'}")
    print(f"\n{verdict}")
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_cache", markdown_table(title, rows) + "\n"
                  + markdown_table("cold run, per stage (s)", per_stage) + f"\n{verdict}\n", skip=args.no_readme)
    write_json(args.json, {"runs": runs, "rows": rows})


if __name__ == "__main__":
    main()
