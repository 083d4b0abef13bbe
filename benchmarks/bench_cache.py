"""Benchmark: the stage cache on the default dataset.

Runs ``python -m pipeline +stage=all`` four times in one fresh data folder, as
a user would, and prints each run's wall time and what every stage did
(computed or cached, from the run's ``outputs.json``), beside the targets:

1. cold: nothing computed yet (the synthetic dataset is generated too);
2. warm: the same command again (target: <= 5 s);
3. one ``plan.*`` change (``plan.rho``): only plan reruns (target: about plan's cold time);
4. one ``fpca.*`` change (``fpca.n_components``): fpca and plan rerun (target: about their cold times).

Each stage's own time comes from the run log (``stage <name> done in ...``).

Then the cost of the content checksums, measured on the cold run's outputs in
this process (targets: at most 10 % of the warm run, 5 % of the cold run):

* warm: a cached stage is reused only when its files match their checksums;
  what that costs is the verification of the warm run's outputs
  (``StageOutput.problems`` of each), timed here, beside the warm run's wall
  time less it (the baseline: the same run without checksum verification);
* cold: each file is hashed once as it is written (its manifest's and
  ``output.json``'s checksums); the time to hash them all, beside the cold
  run's wall time less it;
* the same files hashed with SHA-256 and BLAKE3 (if installed), the
  alternatives to XXH3 (``pipeline/core/io/checksums.py``).

Usage: python benchmarks/bench_cache.py [--json PATH] [--keep DIR] [--small]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
STAGES = ("synth", "calibrate", "identify", "normalize", "fpca", "plan", "evaluate")
WARM_TARGET_S = 5.0
DONE = re.compile(r"stage (\w+) done in ([0-9.]+) s")
WARM_CHECKSUM_TARGET = 0.10  # verifying the warm run's outputs: at most this share of the warm run
COLD_CHECKSUM_TARGET = 0.05  # hashing the cold run's outputs as they are written: at most this share of it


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
    return {"run": name, "wall_s": seconds, "stage_s": stage_s, "status": status, "outputs": outputs}


def _hash_files(files: list[Path], make: Callable[[], Any]) -> float:
    """Seconds to hash every file with ``make()``'s hash object (chunks as the pipeline reads them)."""
    from pipeline.core.io.checksums import CHUNK_BYTES

    start = timer()
    for path in files:
        digest = make()
        with open(path, "rb") as handle:
            while chunk := handle.read(CHUNK_BYTES):
                digest.update(chunk)
    return timer() - start


def checksum_cost(work: Path, runs: list[dict]) -> dict:
    """The checksum work of the cold and warm runs, timed on their outputs (best of 3: the files are cached)."""
    import xxhash

    from pipeline.core.runs.store import StageOutput

    folders = [Path(entry["folder"]) for entry in runs[1]["outputs"].values()]  # the warm run's outputs
    outputs = [StageOutput(f.parent.parent, f.parent.name, f.name, {}, home=f.parent) for f in folders]
    verify_s = min(_time(lambda: [o.problems() for o in outputs]) for _ in range(3))
    problems = [p for o in outputs for p in o.problems()]
    if problems:
        raise SystemExit(f"the warm run's outputs do not verify: {problems[:3]}")
    files = sorted({p for o in outputs for name in o.read_description()["files"] for p in [o.folder / name]})
    n_bytes = sum(p.stat().st_size for p in files)
    hashers: dict[str, Callable[[], Any]] = {"xxh3_128 (used)": xxhash.xxh3_128, "sha256": hashlib.sha256}
    try:
        import blake3

        hashers["blake3"] = blake3.blake3
    except ImportError:
        pass
    speeds = {name: min(_hash_files(files, make) for _ in range(3)) for name, make in hashers.items()}
    return {"verify_s": verify_s, "hash_s": speeds, "n_files": len(files), "n_bytes": n_bytes}


def _time(fn: Callable[[], Any]) -> float:
    start = timer()
    fn()
    return timer() - start


def checksum_rows(runs: list[dict], cost: dict) -> list[dict]:
    """Warm and cold wall time with and without the checksum work, beside the targets."""
    cold, warm = runs[0]["wall_s"], runs[1]["wall_s"]
    hash_s = cost["hash_s"]["xxh3_128 (used)"]
    rows = []
    for name, wall, work, target in (("warm", warm, cost["verify_s"], WARM_CHECKSUM_TARGET),
                                     ("cold", cold, hash_s, COLD_CHECKSUM_TARGET)):
        base = wall - work
        rows.append({"run": name, "wall s": wall, "checksum work s": work, "without it s (baseline)": base,
                     "added": f"{100 * work / base:.1f} %", "target": f"<= {100 * target:.0f} %",
                     "met": "yes" if work <= target * base else "NO"})
    return rows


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
        cost = checksum_cost(work, runs)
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
    checks = checksum_rows(runs, cost)
    checks_title = (f"content checksums: {cost['n_files']} files, {cost['n_bytes'] / 1e6:.0f} MB "
                    "(the warm run's outputs)")
    speeds = [{"hash": name, "s": s, "GB/s": cost["n_bytes"] / s / 1e9} for name, s in cost["hash_s"].items()]
    print_table(checks_title, checks)
    print_table("the same files, hashed by each candidate (best of 3)", speeds)
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_cache", markdown_table(title, rows) + "\n"
                  + markdown_table("cold run, per stage (s)", per_stage) + f"\n{verdict}\n\n"
                  + markdown_table(checks_title, checks) + "\n"
                  + markdown_table("the same files, hashed by each candidate (best of 3)", speeds),
                  skip=args.no_readme)
    write_json(args.json, {"runs": runs, "rows": rows, "checksums": cost, "checksum_rows": checks})


if __name__ == "__main__":
    main()
