"""Benchmark: the whole default dataset through calibrate + identify, timed and scored.

Runs ``python -m pipeline +stage=calibrate`` then ``+stage=identify`` (the
real command line, default settings, all cores) on a raw dataset and prints
the wall time of each next to its goal (both under 60 s on a 2-core
machine), then scores the outputs against ``truth/``: calibration
errors per subject (bone lengths within 2 mm, shoulder offset within 5 mm)
and per-trial, per-joint RMSE of the identified angles (median <= 1 deg,
95th percentile <= 3 deg).

Usage: python benchmarks/bench_calibrate_identify.py [--raw-root DIR] [--name synthetic]
       [--processed DIR] [--json PATH] [--keep] [-- extra overrides]
Without ``--raw-root`` the default dataset (33 x 30 x 3) is generated first
into a temporary folder (not timed).
"""

from __future__ import annotations

import argparse
import atexit
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 60.0


def run_stage(stage: str, overrides: list[str], run_dir: Path) -> float:
    start = timer()
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline", f"+stage={stage}", *overrides, f"hydra.run.dir={run_dir}"],
        cwd=REPO, capture_output=True, text=True,
    )
    elapsed = timer() - start
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise SystemExit(f"stage {stage} failed (exit {proc.returncode})")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--raw-root", default=None, help="paths.raw holding the dataset (default: generate it)")
    parser.add_argument("--name", default="synthetic", help="dataset.name")
    parser.add_argument("--processed", default=None, help="paths.processed for the outputs (default: a temp folder)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (generated data, outputs)")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for both stages")
    args = parser.parse_args()

    import pyarrow.parquet as pq

    from pipeline.core.markers.models import PARAM_NAMES

    work = Path(tempfile.mkdtemp(prefix="bench-cal-id-"))
    if not args.keep:
        atexit.register(shutil.rmtree, work, True)  # generated data and outputs go with the run
    raw_root = Path(args.raw_root) if args.raw_root else work / "raw"
    processed = Path(args.processed) if args.processed else work / "processed"
    common = [f"paths.raw={raw_root}", f"paths.processed={processed}", f"dataset.name={args.name}",
              "compute.progress=false", *args.overrides]
    print(f"the dataset in {raw_root}, generated if it is not there for these settings (not timed) ...")
    run_stage("synth", common + ["rerun=off"], work / "run-synth")
    t_cal = run_stage("calibrate", common, work / "run-calibrate")
    t_id = run_stage("identify", common, work / "run-identify")

    # The folders these runs used, from their outputs.json: the raw dataset's and each stage's keyed folder.
    def folder(run: str, stage: str) -> Path:
        return Path(json.loads((work / run / "outputs.json").read_text())[stage]["folder"])

    raw_dir = folder("run-synth", "synth")
    cal_dir, id_dir = folder("run-calibrate", "calibrate"), folder("run-identify", "identify")
    cal = pq.read_table(cal_dir / "calibration.parquet").to_pandas().set_index("subject")
    truth = pq.read_table(raw_dir / "truth" / "subjects.parquet").to_pandas().set_index("subject").loc[cal.index]
    err = cal[list(PARAM_NAMES)] - truth[list(PARAM_NAMES)]
    bone = err[["l_ua_mm", "l_fa_mm"]].abs().to_numpy()
    shoulder = np.linalg.norm(err[["t_x_mm", "t_y_mm", "t_z_mm"]].to_numpy(), axis=1)

    joints = pq.read_table(id_dir / "joints").to_pandas()
    true_q = pq.read_table(raw_dir / "truth" / "joints.parquet").to_pandas()
    merged = joints.merge(true_q, on=["subject", "task", "rep", "frame"], suffixes=("", "_t"))
    qs = [f"q{i}" for i in range(1, 8)]
    e = np.degrees(np.stack([merged[q] - merged[q + "_t"] for q in qs], axis=1))
    groups = merged.groupby(["subject", "task", "rep"]).indices
    rmse = np.array([np.sqrt(np.mean(e[i] ** 2, axis=0)) for i in groups.values()])
    trials = pq.read_table(id_dir / "identify_trials.parquet").to_pandas()
    rejected_c = pq.read_table(cal_dir / "calibrate_rejected.parquet").num_rows
    rejected_i = pq.read_table(id_dir / "identify_rejected.parquet").num_rows

    time_rows = [
        {"stage": "calibrate", "wall_s": t_cal},
        {"stage": "identify", "wall_s": t_id},
        {"stage": f"calibrate + identify (goal < {GOAL_S:.0f} s)", "wall_s": t_cal + t_id},
    ]
    cal_rows = [
        {"figure": "bone length |error| max (goal < 2 mm)", "l_ua_mm": float(bone[:, 0].max()),
         "l_fa_mm": float(bone[:, 1].max())},
        {"figure": "bone length |error| median", "l_ua_mm": float(np.median(bone[:, 0])),
         "l_fa_mm": float(np.median(bone[:, 1]))},
        {"figure": "shoulder offset |error| max / median (goal < 5 mm)", "l_ua_mm": float(shoulder.max()),
         "l_fa_mm": float(np.median(shoulder))},
    ]
    rmse_rows = [
        {"stat": "median (goal <= 1 deg)", **{q: float(np.median(rmse[:, j])) for j, q in enumerate(qs)}},
        {"stat": "p95 (goal <= 3 deg)", **{q: float(np.percentile(rmse[:, j], 95)) for j, q in enumerate(qs)}},
        {"stat": "max", **{q: float(rmse[:, j].max()) for j, q in enumerate(qs)}},
    ]
    print(f"\n{len(cal)} subjects, {len(groups)} trials, {len(merged)} frames; rejected: {rejected_c} subject(s) "
          f"by calibrate, {rejected_i} by identify; "
          f"innovation RMS median {trials['innovation_rms_mm'].median():.2f} mm")
    print_table("Wall time (2-core machine, all cores)", time_rows)
    print_table("Calibration against the truth (mm)", cal_rows)
    print_table("Per-trial joint RMSE against the truth (deg)", rmse_rows)
    goals = {
        "time": t_cal + t_id < GOAL_S,
        "bone_2mm": bool(bone.max() < 2.0),
        "shoulder_5mm": bool(shoulder.max() < 5.0),
        "median_1deg": bool(np.all(np.median(rmse, axis=0) <= 1.0)),
        "p95_3deg": bool(np.all(np.percentile(rmse, 95, axis=0) <= 3.0)),
    }
    print("\ngoals met:", ", ".join(f"{k}={v}" for k, v in goals.items()))
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_calibrate_identify",
                  f"{len(cal)} subjects, {len(groups)} trials, {len(merged)} frames; rejected: {rejected_c} subject(s) "
                  f"by calibrate, {rejected_i} by identify.\n\n"
                  + "\n".join(markdown_table(t, r) for t, r in (
                      ("Wall time (all cores)", time_rows), ("Calibration against the truth (mm)", cal_rows),
                      ("Per-trial joint RMSE against the truth (deg)", rmse_rows)))
                  + "\ngoals met: " + ", ".join(f"{k}={v}" for k, v in goals.items()) + "\n", skip=args.no_readme)
    write_json(args.json, {"wall_s": time_rows, "calibration": cal_rows, "rmse_deg": rmse_rows, "goals": goals,
                           "n_subjects": len(cal), "n_trials": len(groups), "n_frames": len(merged),
                           "rejected": {"calibrate": rejected_c, "identify": rejected_i}})


if __name__ == "__main__":
    main()
