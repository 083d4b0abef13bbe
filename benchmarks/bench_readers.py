"""Benchmark: import one recorded trial from its Vicon CSV, and from the same trial as C3D and as OpenSim TRC.

Converts one shipped UE-ADL trial (default ``ADL001/ADL001DR1.csv``) to C3D
with ezc3d and to TRC (:func:`pipeline.stages.synth.formats.write_trc`),
then times :func:`pipeline.stages.synth.formats.read_recording` on the three
files (the best and the median of ``--repeat`` reads each, after one warm-up
read, and the median per frame) and prints them side by side, next to the
targets (C3D and TRC import no slower than the CSV import per frame). A
fourth row times the same C3D read entirely by ezc3d
(``read_c3d(use_ezc3d=True)``, the reader for files the direct numpy path
leaves to it): the baseline of the direct path.

Usage: python benchmarks/bench_readers.py [--trial ADL001/ADL001DR1.csv] [--repeat 30] [--json PATH]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from _common import print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"


def _times_ms(read, path: Path, repeat: int) -> list[float]:
    read(path)  # warm-up: imports, page cache
    out = []
    for _ in range(repeat):
        start = timer()
        read(path)
        out.append((timer() - start) * 1e3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trial", default="ADL001/ADL001DR1.csv", help="a trial under shared/data/ue_adl")
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    args = parser.parse_args()

    from pipeline.stages.synth.formats import read_c3d, read_recording, write_c3d, write_trc

    csv = UE_ADL / args.trial
    trial = read_recording(csv)
    with tempfile.TemporaryDirectory(prefix="bench-readers-") as tmp:
        c3d = Path(tmp) / (csv.stem + ".c3d")
        write_c3d(c3d, trial.rate_hz, trial.marker_names, trial.markers_mm)
        trc = Path(tmp) / (csv.stem + ".trc")
        write_trc(trc, trial.rate_hz, trial.marker_names, trial.markers_mm)
        files = {"csv": csv, "c3d": c3d, "trc": trc, "c3d (ezc3d)": c3d}
        frames = {fmt: read_recording(path).markers_mm.shape[0] for fmt, path in files.items()}
        sizes = {fmt: path.stat().st_size for fmt, path in files.items()}
        times = {fmt: _times_ms(read_recording, files[fmt], args.repeat) for fmt in ("csv", "c3d", "trc")}
        times["c3d (ezc3d)"] = _times_ms(lambda p: read_c3d(p, use_ezc3d=True), c3d, args.repeat)
    n_frames, n_markers, _ = trial.markers_mm.shape
    per_frame_us = {fmt: statistics.median(t) * 1e3 / frames[fmt] for fmt, t in times.items()}
    rows = [
        {"format": fmt, "best (ms)": min(t), "median (ms)": statistics.median(t),
         "median per frame (us)": per_frame_us[fmt], "file (KiB)": sizes[fmt] / 1024}
        for fmt, t in times.items()
    ]
    ratios = {fmt: per_frame_us[fmt] / per_frame_us["csv"] for fmt in ("c3d", "trc")}
    title = f"read_recording, {csv.name}: {n_frames} frames x {n_markers} markers, {args.repeat} reads"
    verdicts = [f"{fmt.upper()} / CSV median time per frame: {r:.2f} (target <= 1: {'met' if r <= 1.0 else 'NOT met'})"
                for fmt, r in ratios.items()]
    print_table(title, rows)
    print("\n".join(verdicts))
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_readers", markdown_table(title, rows) + "\n" + "\n\n".join(verdicts) + "\n",
                  skip=args.no_readme)
    write_json(args.json, {"trial": args.trial, "n_frames": n_frames, "n_markers": n_markers, "times_ms": times,
                           "sizes_bytes": sizes, "per_frame_us": per_frame_us, "ratio_c3d_csv": ratios["c3d"],
                           "ratio_trc_csv": ratios["trc"]})


if __name__ == "__main__":
    main()
