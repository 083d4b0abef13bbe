"""Benchmark: memory and time of synth -> fpca as the subject count grows.

For each subject count, runs the stages synth..fpca (plan left out) in a fresh
data folder and prints the peak resident memory over the process tree (the
pipeline's process and its workers) and the wall time per frame, each row
beside the first subject count's figures (targets: peak RSS at 330 subjects
<= 1.5x that at 33; time per frame within 20 % of the 33-subject figure),
then each stage's own peak and time.

By default each stage runs in a ``python -m pipeline +stage=<stage>`` process
of its own, one after the other (how the baseline was measured);
``--one-process`` runs them all in one ``+stage=[synth,...,fpca]`` process
(what carries over from one stage to the next counts too), each stage's peak
then taken over the time its log lines say it ran.

Usage: python benchmarks/bench_scale.py [--subjects 33 99 330] [--one-process] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path

from _common import PeakMemory, print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
STAGES = ("synth", "calibrate", "identify", "normalize", "fpca")
DONE = re.compile(r"stage (\w+) done in ([0-9.]+) s")
#: A stage's first and last log lines: ``[<time>][pipeline.runner][INFO] - stage <name>: ...`` / ``... done in``.
STAGE_LINE = re.compile(r"^\[([0-9-]+ [0-9:,]+)\]\[pipeline\.runner\]\[INFO\] - stage (\w+)(:| done in)")


def _command(stages: str, n_subjects: int, work: Path, run_name: str) -> list[str]:
    return [sys.executable, "-m", "pipeline", f"+stage={stages}", f"dataset.subjects={n_subjects}",
            f"dataset.name=scale{n_subjects}", f"paths.raw={work / 'raw'}", f"paths.processed={work / 'processed'}",
            f"hydra.run.dir={work / 'runs' / run_name}", "rerun=off", "tracking.enabled=false",
            "compute.progress=false"]


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{what} failed:\n{proc.stderr[-3000:]}\n{proc.stdout[-3000:]}")


def _stage_spans(log: str) -> dict[str, tuple[float, float]]:
    """(start, end) wall time of each stage, from its first and last runner log lines."""
    spans: dict[str, list[float]] = {}
    for line in log.splitlines():
        m = STAGE_LINE.match(line)
        if m:
            t = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp()
            spans.setdefault(m.group(2), [t, t])[1] = t
    return {name: (a, b) for name, (a, b) in spans.items()}


def run(n_subjects: int, one_process: bool) -> dict:
    work = Path(tempfile.mkdtemp(prefix=f"bench-scale-{n_subjects}-"))
    try:
        seconds: dict[str, float] = {}
        peaks: dict[str, float] = {}
        start = timer()
        if one_process:
            with PeakMemory(keep_samples=True) as memory:
                _run(_command(f"[{','.join(STAGES)}]", n_subjects, work, "all"),
                     f"synth..fpca at {n_subjects} subjects")
            log = (work / "runs" / "all" / "pipeline.log").read_text()
            seconds.update({m.group(1): float(m.group(2)) for m in DONE.finditer(log)})
            for stage, (a, b) in _stage_spans(log).items():
                # Log times have ms resolution; half a sampling interval either side.
                inside = [rss for t, rss in memory.samples if a - 0.05 <= t <= b + 0.05]
                peaks[stage] = max(inside, default=0) / 2**30
            peak = memory.peak_bytes / 2**30
        else:
            for stage in STAGES:
                with PeakMemory() as memory:
                    _run(_command(stage, n_subjects, work, stage), f"{stage} at {n_subjects} subjects")
                peaks[stage] = memory.peak_bytes / 2**30
                log = (work / "runs" / stage / "pipeline.log").read_text()
                seconds.update({m.group(1): float(m.group(2)) for m in DONE.finditer(log)})
            peak = max(peaks.values())
        wall = timer() - start
        outputs = work / "runs" / ("all" if one_process else "synth") / "outputs.json"
        raw_dir = json.loads(outputs.read_text())["synth"]["folder"]
        manifest = json.loads((Path(raw_dir) / "manifest.json").read_text())  # the keyed dataset the run wrote
        return {"subjects": n_subjects, "frames": manifest["n_frames"], "wall_s": wall, "one_process": one_process,
                "peak_gib": peak, "stage_peak_gib": peaks, "stage_s": seconds}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subjects", type=int, nargs="+", default=[33, 99, 330])
    parser.add_argument("--one-process", action="store_true", help="run synth..fpca in one +stage=[...] process")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    args = parser.parse_args()
    results = []
    for n in args.subjects:
        results.append(run(n, args.one_process))
        r = results[-1]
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
    mode = "one +stage=[synth,...,fpca] process" if args.one_process else "one process per stage"
    title = (f"synth -> fpca, {mode}, per subject count (targets: peak vs 33 subjects <= 1.5, "
             "time per frame vs 33 within 1.2)")
    stage_peaks = [{"subjects": r["subjects"], **{s: r["stage_peak_gib"].get(s, float("nan")) for s in STAGES}}
                   for r in results]
    print_table(title, rows)
    print_table("peak RSS (GiB, process tree) while each stage ran", stage_peaks)
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_scale", markdown_table(title, rows) + "\n"
                  + markdown_table("peak RSS (GiB, process tree) while each stage ran", stage_peaks),
                  skip=args.no_readme)
    write_json(args.json, {"runs": results, "rows": rows})


if __name__ == "__main__":
    main()
