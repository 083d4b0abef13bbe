"""Benchmark: memory and time of synth -> fpca as the subject count grows (issue 9, item 6).

For each subject count, runs the stages synth..fpca (plan left out) one
``python -m pipeline +stage=<stage>`` process after the other in a fresh data
folder, and prints the peak resident memory over the process tree (the
process and its workers) and the wall time per frame, each row beside the
first subject count's figures (targets: peak RSS at 330 subjects <= 1.5x that
at 33; time per frame within 20 % of the 33-subject figure), then each
stage's own peak and time.

Usage: python benchmarks/bench_scale.py [--subjects 33 99 330] [--json PATH]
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import PeakMemory, print_table, timer, write_json  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STAGES = ("synth", "calibrate", "identify", "normalize", "fpca")
DONE = re.compile(r"stage (\w+) done in ([0-9.]+) s")


def run(n_subjects: int) -> dict:
    work = Path(tempfile.mkdtemp(prefix=f"bench-scale-{n_subjects}-"))
    try:
        seconds: dict[str, float] = {}
        peaks: dict[str, float] = {}
        start = timer()
        for stage in STAGES:
            with PeakMemory() as memory:
                cmd = [sys.executable, "-m", "pipeline", f"+stage={stage}", f"dataset.subjects={n_subjects}",
                       f"dataset.name=scale{n_subjects}", f"paths.raw={work / 'raw'}", f"paths.processed={work / 'processed'}",
                       f"hydra.run.dir={work / 'runs' / stage}", "rerun=off", "tracking.enabled=false", "compute.progress=false"]
                proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise SystemExit(f"{stage} at {n_subjects} subjects failed:\n{proc.stderr[-3000:]}")
            peaks[stage] = memory.peak_bytes / 2**30
            log = (work / "runs" / stage / "pipeline.log").read_text()
            seconds.update({m.group(1): float(m.group(2)) for m in DONE.finditer(log)})
        wall = timer() - start
        manifest = json.loads((work / "raw" / f"scale{n_subjects}" / "manifest.json").read_text())
        return {"subjects": n_subjects, "frames": manifest["n_frames"], "wall_s": wall,
                "peak_gib": max(peaks.values()), "stage_peak_gib": peaks, "stage_s": seconds}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subjects", type=int, nargs="+", default=[33, 99, 330])
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args()
    results = []
    for n in args.subjects:
        results.append(run(n))
        r, base = results[-1], results[0]
        print(f"{n} subjects: {r['frames']} frames, {r['wall_s']:.1f} s, peak {r['peak_gib']:.2f} GiB", flush=True)
    base = results[0]
    rows = []
    for r in results:
        per_frame = 1e6 * r["wall_s"] / r["frames"]
        base_per_frame = 1e6 * base["wall_s"] / base["frames"]
        rows.append({
            "subjects": r["subjects"], "frames": r["frames"], "wall s": r["wall_s"],
            "us per frame": per_frame, "vs first": per_frame / base_per_frame,
            "peak GiB": r["peak_gib"], "peak vs first": r["peak_gib"] / base["peak_gib"],
            **{f"{s} s": r["stage_s"].get(s, float("nan")) for s in STAGES},
        })
    print_table("synth -> fpca, one run per subject count (targets: peak vs 33 subjects <= 1.5, time per frame vs 33 within 1.2)", rows)
    print_table("peak RSS (GiB, process tree) of each stage's process",
                [{"subjects": r["subjects"], **{s: r["stage_peak_gib"][s] for s in STAGES}} for r in results])
    write_json(args.json, {"runs": results, "rows": rows})


if __name__ == "__main__":
    main()
