"""Identified UE-ADL angles against the database's own angle files (a stop-gap until ``pipeline.recorded_check``).

``python tools/shoulder_check.py [--data data] [--ue-adl ../shared/data/ue_adl] [--json out.json]``

Reads the ``identify/all`` joints, the ``calibrate/all`` table and the raw
dataset of ``dataset=ue_adl`` under ``--data``, and each accepted trial's
``ADLnnnXRkangles.csv`` (degrees, trimmed to the movement at 3 % of peak finger
speed, low-pass filtered: the trimmed file starts some frames into our
untrimmed recording, hence the lag search). Per trial and signal: the lag at
which the trimmed reference best matches a window of ours (least RMSE once
each one's mean is removed), the correlation ``|r|`` at that lag, that RMSE,
and the range ratio (ours / theirs). The lag is not the one of the largest
correlation: a monotone reach correlates almost as well with the slow drift of
the rest after it (participant 2, reaching across, trial 4: r 0.995 at a
window with 4 % of the reference's range). Signals:

* ``elbow``: q4 against ``elbow flexion-extension``;
* ``elevation``: the humerus elevation from q1..q3, the angle between the
  humerus (``R_ua e_y`` in the trunk frame) and the trunk's downward vertical
  (-z), against ``Shoulder flexion-extension`` (issue 10's measure);
* ``elevation_girdle``: the same humerus direction expressed in the frame of
  the arm-side acromion cluster (its per-frame rigid fit to its static layout,
  in the trunk frame; identity at the static trial), against the same column.
  The database's shoulder angles are relative to the shoulder girdle: on the
  raw markers, the thorax-referenced elevation minus their flexion follows
  their ``Scap_Y`` (girdle rotation) with r > 0.97 on every combing trial.

Prints the per-task medians (and the trials with ``--trials``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's pipeline

from pipeline.config.chest import ChestFrameConfig
from pipeline.core.artifacts.calibration import read_calibration
from pipeline.core.artifacts.joints import read_joints
from pipeline.core.artifacts.raw import read_manifest, read_subject_trials
from pipeline.core.chest_frame import arm_in_chest_frame
from pipeline.core.cluster_model import MARKER_SETS
from pipeline.core.markers import kabsch_frames
from pipeline.core.subject_markers import marker_model_for

LETTER = {9: "F", 12: "D", 17: "C", 18: "A"}
COLUMNS = {"elbow": "elbow flexion-extension", "elevation": "Shoulder flexion-extension",
           "elevation_girdle": "Shoulder flexion-extension"}


def lag_fit(reference: np.ndarray, ours: np.ndarray) -> dict[str, float]:
    """At the lag of least RMSE after offset removal: |r|, that RMSE (deg), range ratio, the lag (frames)."""
    n = len(reference)
    if len(ours) < n:
        ours = np.concatenate([ours, np.full(n - len(ours), ours[-1])])
    windows = np.lib.stride_tricks.sliding_window_view(ours, n)  # (lags, n)
    a = reference - reference.mean()
    b = windows - windows.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (b @ a) / (np.linalg.norm(b, axis=1) * np.linalg.norm(a))
    rmse = np.sqrt(np.mean((b - a) ** 2, axis=1))
    lag = int(np.argmin(rmse))
    seg = windows[lag]
    err = (seg - seg.mean()) - a
    return {"r": float(abs(r[lag])), "rmse_deg": float(np.sqrt(np.mean(err**2))),
            "range_ratio": float(np.ptp(seg) / np.ptp(reference)), "lag": lag}


def girdle_rotations(raw_dir: Path, subject: int, tasks: list[int]) -> dict[tuple, np.ndarray]:
    """Per trial, the arm-side acromion cluster's rotation in the trunk frame, shape (n, 3, 3)."""
    manifest = read_manifest(raw_dir)
    model = marker_model_for(manifest, raw_dir, subject, 80.0)
    chest = ChestFrameConfig()
    cluster = MARKER_SETS[manifest["marker_model"]].right_shoulder
    rows = [model.reference_names.index(n) for n in cluster]
    out = {}
    for trial in read_subject_trials(raw_dir, subject, tasks):
        ref = trial.select(model.reference_names)
        in_trunk, _ = arm_in_chest_frame(trial.select(cluster), ref, model.reference_layout_mm, outlier_mm=chest.outlier_mm,
                                         smooth_frames=chest.smooth_frames, max_gap_frames=chest.max_gap_frames)
        R, _ = kabsch_frames(in_trunk, model.reference_layout_mm[rows])
        out[tuple(trial.key)] = R
    return out


def elevation_deg(q_rad: np.ndarray, girdle: np.ndarray | None = None) -> np.ndarray:
    """Angle (deg) of the humerus from the downward vertical, trunk frame or girdle frame."""
    u = Rotation.from_euler("YZX", q_rad[:, :3]).as_matrix()[:, :, 1]  # R_ua e_y
    if girdle is not None:
        u = np.einsum("nji,nj->ni", girdle, u)
        u = pd.DataFrame(u).interpolate(limit_direction="both").to_numpy()
    return np.degrees(np.arccos(np.clip(-u[:, 2], -1.0, 1.0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data"))
    parser.add_argument("--name", default="ue_adl")
    parser.add_argument("--ue-adl", type=Path, default=Path("../shared/data/ue_adl"))
    parser.add_argument("--identify", type=Path, help="an identify output folder (default: <data>/processed/<name>/identify/all)")
    parser.add_argument("--calibrate", type=Path, help="a calibrate output folder (default: .../calibrate/all)")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--trials", action="store_true")
    args = parser.parse_args()
    processed = args.data / "processed" / args.name
    raw_dir = args.data / "raw" / args.name
    joints = read_joints(args.identify or processed / "identify" / "all").to_pandas()
    calibration = read_calibration(args.calibrate or processed / "calibrate" / "all")
    rows = []
    for subject, sub in joints.groupby("subject"):
        girdle = girdle_rotations(raw_dir, int(subject), sorted(sub.task.unique().tolist()))
        for (task, rep), trial in sub.groupby(["task", "rep"]):
            trial = trial.sort_values("frame")
            path = args.ue_adl / f"ADL{subject:03d}" / f"ADL{subject:03d}{LETTER[task]}R{rep}angles.csv"
            reference = pd.read_csv(path)
            q = trial[[f"q{i}" for i in range(1, 8)]].to_numpy()
            ours = {"elbow": np.degrees(q[:, 3]), "elevation": elevation_deg(q),
                    "elevation_girdle": elevation_deg(q, girdle[(subject, task, rep)])}
            row = {"subject": int(subject), "task": int(task), "rep": int(rep)}
            for name, signal in ours.items():
                for k, v in lag_fit(reference[COLUMNS[name]].to_numpy(), signal).items():
                    row[f"{name}_{k}"] = v
            rows.append(row)
    table = pd.DataFrame(rows)
    cols = [c for c in table.columns if c.endswith(("_r", "_rmse_deg", "_range_ratio"))]
    with pd.option_context("display.width", 250, "display.max_columns", 30, "display.float_format", "{:.3f}".format):
        if args.trials:
            print(table.to_string(index=False))
        print("median per task:")
        print(table.groupby("task")[cols].median().to_string())
        print("all trials: median", table[cols].median().round(3).to_dict())
        print(f"elbow |r| min {table.elbow_r.min():.3f}; trials {len(table)}")
    bounds = {s: p for s, p in calibration.items()}
    print("calibrated l_ua, l_fa (mm):", {s: (round(float(p[0]), 1), round(float(p[1]), 1)) for s, p in bounds.items()})
    if args.json:
        args.json.write_text(json.dumps({"trials": rows}, indent=1))


if __name__ == "__main__":
    main()
