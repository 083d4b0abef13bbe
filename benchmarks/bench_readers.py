"""Benchmark: import one recorded trial from its Vicon CSV and from the same trial as C3D.

Converts one shipped UE-ADL trial (default ``ADL001/ADL001DR1.csv``) to C3D
with ezc3d, then times :func:`pipeline.stages.synth.formats.read_recording`
on both files (the best and the median of ``--repeat`` reads each, after one
warm-up read) and prints them side by side, next to the target (C3D import
no slower than the CSV import). A third row times the same C3D read
entirely by ezc3d (``read_c3d(use_ezc3d=True)``, the reader for files the
direct numpy path leaves to it): the baseline of the direct path.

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

    from pipeline.stages.synth.formats import read_c3d, read_recording, write_c3d

    csv = UE_ADL / args.trial
    trial = read_recording(csv)
    with tempfile.TemporaryDirectory(prefix="bench-readers-") as tmp:
        c3d = Path(tmp) / (csv.stem + ".c3d")
        write_c3d(c3d, trial.rate_hz, trial.marker_names, trial.markers_mm)
        sizes = {"csv": csv.stat().st_size, "c3d": c3d.stat().st_size}
        times = {"csv": _times_ms(read_recording, csv, args.repeat), "c3d": _times_ms(read_recording, c3d, args.repeat),
                 "c3d (ezc3d)": _times_ms(lambda p: read_c3d(p, use_ezc3d=True), c3d, args.repeat)}
        sizes["c3d (ezc3d)"] = sizes["c3d"]
    n_frames, n_markers, _ = trial.markers_mm.shape
    rows = [
        {"format": fmt, "best (ms)": min(t), "median (ms)": statistics.median(t), "file (KiB)": sizes[fmt] / 1024}
        for fmt, t in times.items()
    ]
    ratio = statistics.median(times["c3d"]) / statistics.median(times["csv"])
    title = f"read_recording, {csv.name}: {n_frames} frames x {n_markers} markers, {args.repeat} reads"
    verdict = f"C3D / CSV median time: {ratio:.2f} (target <= 1: {'met' if ratio <= 1.0 else 'NOT met'})"
    print_table(title, rows)
    print(verdict)
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_readers", markdown_table(title, rows) + f"\n{verdict}\n", skip=args.no_readme)
    write_json(args.json, {"trial": args.trial, "n_frames": n_frames, "n_markers": n_markers, "times_ms": times,
                           "sizes_bytes": sizes, "ratio_c3d_csv": ratio})


if __name__ == "__main__":
    main()
