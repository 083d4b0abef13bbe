"""``python -m pipeline.recorded_check [SOURCE] [--json PATH]``: identified angles against the database's own.

SOURCE is a run folder (its ``outputs.json`` names the identify output and the
raw dataset it used), an identify output folder (``data/processed/<dataset>/
identify/<key>`` or its alias ``identify/<tag>``) or its ``joints/`` folder;
default ``data/processed/ue_adl/identify/all``, the ``ue_adl`` dataset's
current identification. The raw dataset (for the fingertip marker that
aligns each trial in time) is the run's, or the one the identify output read
(the synth key its ``output.json`` names: ``<processed>/../raw/<dataset>/<key>``),
or ``--raw``.

For each trial of the raw dataset that has an angle file in the recorded
folder (``--recorded-dir``, default the ``ue_adl`` dataset's
``dataset.recorded_dir``), UE-ADL ``ADLnnn<task><side><trial>angles.csv``:
the elbow flexion (q4) against ``elbow flexion-extension`` and the humerus
elevation (from q1..q3) against ``Shoulder flexion-extension``, measured from
the trunk's vertical and, where the marker set has acromion clusters, in the
arm-side acromion cluster's frame (``humerus_elevation_girdle``: the
database's shoulder angles are relative to the shoulder girdle; the trunk
frame as calibrate and identify build it with the default ``chest.*``); best-lag
``|r|`` within ``--max-lag-s`` of the fingertip-speed alignment, RMSE after
removing lag and offset, range ratio (the method:
:mod:`pipeline.recorded_check.comparison`). Prints a Markdown table per
task (median and min) and the trials that could not be compared (rejected by
identify, no fingertip); ``--json PATH`` writes the summary and every trial's
figures. Exit code 2 with one line on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config.arm import ArmConfig
from pipeline.config.chest import ChestFrameConfig
from pipeline.core.artifacts.joints import read_joints
from pipeline.core.artifacts.raw import Trial, read_manifest, read_subject_trials
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.io.files import read_json
from pipeline.core.markers.chest import arm_in_chest_frame
from pipeline.core.markers.markerset import MarkerSet, TrunkKind
from pipeline.core.runs.store import OUTPUT_FILE
from pipeline.core.subjects.loading import marker_model_for
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import DataError, PipelineError
from pipeline.core.vocabulary.trials import as_key
from pipeline.recorded_check.comparison import (
    ANGLES,
    best_lag_fit,
    girdle_rotations,
    humerus_elevation_rad,
    lag_window,
    lowpass,
    markdown_table,
    point_speed,
    resample,
    speed_alignment,
    summarise,
)
from pipeline.stages.synth.recorded_comparison import FINGER_SPEED_COLUMN, angle_files, read_angles

DEFAULT_SOURCE = Path("data/processed/ue_adl/identify/all")


def resolve_source(source: Path) -> tuple[Path, Path | None]:
    """(identify output folder, raw dataset folder if known) of a run folder, identify folder or joints folder."""
    if (source / "outputs.json").is_file():
        outputs = read_json(source / "outputs.json")
        if "identify" not in outputs:
            raise DataError(f"{source / 'outputs.json'}: the run has no identify output")
        raw = outputs.get("synth", {}).get("folder")
        return Path(outputs["identify"]["folder"]), Path(raw) if raw else None
    if (source / "joints").is_dir():
        return source, None
    if source.name == "joints" and source.is_dir():
        return source.parent, None
    raise DataError(f"{source}: not a run folder (outputs.json), an identify output (joints/) or a joints folder")


def default_raw(identify_dir: Path) -> Path:
    """The raw dataset an identify output read: ``<processed>/<dataset>/identify/<key>`` (or an alias of it) ->
    ``<processed>/../raw/<dataset>/<synth key>``, the key its ``output.json`` names among its inputs."""
    key_dir = identify_dir.resolve()
    description = key_dir / OUTPUT_FILE
    if not description.is_file():
        raise DataError(f"{key_dir}: no {OUTPUT_FILE} naming the raw dataset it read; pass --raw")
    synth = read_json(description).get("inputs", {}).get("synth")
    if not synth:
        raise DataError(f"{description}: names no synth input (the raw dataset); pass --raw")
    return key_dir.parents[3] / "raw" / key_dir.parents[1].name / synth


def default_recorded_dir() -> Path:
    """The ``ue_adl`` dataset's ``dataset.recorded_dir`` under the default config."""
    from pipeline.config import compose_config, resolve_config
    from pipeline.stages.synth.library import recorded_dir

    return recorded_dir(resolve_config(compose_config(["dataset=ue_adl"])))


def _rejections(identify_dir: Path) -> dict[str, str]:
    path = identify_dir / rejected_file("identify")
    if not path.exists():
        return {}
    table = pd.read_parquet(path)
    return dict(zip(table["key"], table["reason"], strict=True))


def _girdle(manifest: dict[str, Any], raw_dir: Path, subject: int, marker_set: MarkerSet
            ) -> Callable[[Trial], np.ndarray] | None:
    """Per trial, the arm-side acromion cluster's rotation in the trunk frame (None without acromion clusters)."""
    cluster = marker_set.trunk.right_acromion
    if marker_set.trunk.kind != TrunkKind.sternum_acromions or len(cluster) < 3:
        return None
    model = marker_model_for(manifest, raw_dir, subject, ArmConfig().hand_length_mm)
    rows = [model.reference_names.index(n) for n in cluster]
    chest = ChestFrameConfig()

    def rotations(trial: Trial) -> np.ndarray:
        in_trunk, _ = arm_in_chest_frame(trial.select(cluster), trial.select(model.reference_names),
                                         model.reference_layout_mm, outlier_mm=chest.outlier_mm,
                                         smooth_frames=chest.smooth_frames, max_gap_frames=chest.max_gap_frames)
        return girdle_rotations(in_trunk, model.reference_layout_mm[rows])

    return rotations


def compare_run(identify_dir: Path, raw_dir: Path, recorded_dir: Path, *, max_lag_s: float, lowpass_hz: float,
                reference_rate_hz: float, fingertip: str) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """Every trial's figures (one row per trial and angle) and the trials not compared (key, reason)."""
    manifest = read_manifest(raw_dir)
    rate_hz = float(manifest["rate_hz"])
    if "marker_set" not in manifest:
        raise DataError(f"{raw_dir}: the raw manifest names no marker set: not a recorded dataset")
    marker_set = MarkerSet.from_dict(manifest["marker_set"], str(raw_dir / "manifest.json"))
    letter_of = {m.task: letter for letter, m in marker_set.tasks.items()}  # paper task -> the database's task label
    side = marker_set.files.keep.get("side", "R")
    references = angle_files(recorded_dir, side)
    if not references:
        raise DataError(f"{recorded_dir}: no angle files (ADLnnnXYkangles.csv) of side {side}")
    joints = read_joints(identify_dir, columns=["subject", "task", "rep", "frame", *JOINT_COLUMNS]).to_pandas()
    by_trial = {as_key(k): g.sort_values("frame") for k, g in joints.groupby(["subject", "task", "rep"])}
    rejected = _rejections(identify_dir)
    max_lag = int(round(max_lag_s * rate_hz))
    rows, skipped = [], []
    for subject in manifest["subjects"]:
        trials = {t.key: t for t in read_subject_trials(raw_dir, int(subject), manifest["tasks"])}
        girdle = _girdle(manifest, raw_dir, int(subject), marker_set)
        for key, trial in sorted(trials.items()):
            label = str(key)
            path = references.get((key.subject, letter_of.get(key.task, "?"), side, key.rep))
            if path is None:
                continue  # the database has no angles for this trial: nothing to compare
            if key not in by_trial:
                skipped.append({"trial": label, "reason": "not identified: " + rejected.get(label, "no joint angles")})
                continue
            q = by_trial[key][list(JOINT_COLUMNS)].to_numpy()
            q = lowpass(q, rate_hz, lowpass_hz)
            ours = {"elbow_flexion": np.rad2deg(q[:, 3]), "humerus_elevation": np.rad2deg(humerus_elevation_rad(q))}
            if girdle is not None:
                rotation = girdle(trial)
                if len(rotation) == len(q):
                    ours["humerus_elevation_girdle"] = np.rad2deg(humerus_elevation_rad(q, rotation))
            reference = read_angles(path)
            nominal = None
            if fingertip in trial.marker_names:
                speed = point_speed(trial.select([fingertip])[:, 0], rate_hz)
                if len(speed) == len(q):
                    nominal = speed_alignment(speed, resample(reference[FINGER_SPEED_COLUMN].to_numpy(),
                                                              reference_rate_hz, rate_hz))
            if nominal is None:
                skipped.append({"trial": label, "reason": f"no {fingertip} speed to align by: every lag searched"})
            for angle, (_, column) in ANGLES.items():
                if angle not in ours:
                    continue
                ref = resample(reference[column].to_numpy(), reference_rate_hz, rate_hz)
                lags = lag_window(len(q), len(ref), nominal, max_lag)
                if lags.size == 0:
                    skipped.append({"trial": label, "reason": f"{path.name} ({len(ref)} samples at {rate_hz:g} Hz) "
                                                              f"is longer than the trial ({len(q)} frames)"})
                    break
                fit = best_lag_fit(ours[angle], ref, lags)
                rows.append({
                    "trial": label, "subject": key.subject, "task": key.task, "rep": key.rep, "angle": angle,
                    "r": fit.r, "abs_r": abs(fit.r), "rmse_deg": fit.rmse_deg, "range_ratio": fit.range_ratio,
                    "lag_frames": fit.lag, "lag_s": (fit.lag - (nominal if nominal is not None else 0)) / rate_hz,
                    "aligned_by": "fingertip_speed" if nominal is not None else "all_lags", "reference": path.name,
                })
    if not rows:
        raise DataError(f"{identify_dir}: no identified trial of {raw_dir} has an angle file in {recorded_dir}")
    return pd.DataFrame(rows), skipped


def _finite(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); returns the exit code (2: bad input)."""
    doc = __doc__.split("\n\n")
    parser = argparse.ArgumentParser(prog="python -m pipeline.recorded_check", description=doc[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", nargs="?", type=Path, default=DEFAULT_SOURCE,
                        help=f"run folder, identify output or joints folder (default {DEFAULT_SOURCE})")
    parser.add_argument("--raw", type=Path,
                        help="raw dataset folder (default: the run's, or the one the identify output read, "
                             "<processed>/../raw/<dataset>/<key>)")
    parser.add_argument("--recorded-dir", type=Path,
                        help="folder of the database (default: dataset=ue_adl's recorded_dir)")
    parser.add_argument("--max-lag-s", type=float, default=0.15,
                        help="lags searched either side of the fingertip-speed alignment, s (default 0.15)")
    parser.add_argument("--lowpass-hz", type=float, default=10.0,
                        help="zero-phase 4th-order Butterworth on our angles as the database filters its own; "
                             "0: off (default 10)")
    parser.add_argument("--reference-rate-hz", type=float, default=100.0,
                        help="sampling rate of the angle files (default 100, the UE-ADL capture rate)")
    parser.add_argument("--fingertip", default="RFTP", help="fingertip marker of the raw data (default RFTP)")
    parser.add_argument("--trials", action="store_true", help="also print every trial's figures")
    parser.add_argument("--json", dest="json_path", type=Path, help="write the summary and every trial's figures here")
    args = parser.parse_args(argv)
    try:
        for name in ("max_lag_s", "reference_rate_hz"):
            if not getattr(args, name) > 0:
                raise PipelineError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
        if args.lowpass_hz < 0:
            raise PipelineError(f"--lowpass-hz must be >= 0, got {args.lowpass_hz}")
        identify_dir, raw = resolve_source(args.source)
        raw_dir = args.raw or raw or default_raw(identify_dir)
        recorded = args.recorded_dir or default_recorded_dir()
        trials, skipped = compare_run(identify_dir, raw_dir, recorded, max_lag_s=args.max_lag_s,
                                      lowpass_hz=args.lowpass_hz, reference_rate_hz=args.reference_rate_hz,
                                      fingertip=args.fingertip)
    except (PipelineError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = summarise(trials)
    labels = {str(k): v for k, v in read_manifest(raw_dir).get("task_labels", {}).items()}
    print(f"identified angles of {identify_dir} against {recorded}\n")
    print(markdown_table(summary, labels))
    if args.trials:
        with pd.option_context("display.width", 200, "display.max_rows", None, "display.float_format", "{:.4f}".format):
            print("\n" + trials.drop(columns=["subject", "task", "rep", "reference"]).to_string(index=False))
    if skipped:
        print("\nnot compared (or aligned by every lag):")
        for s in skipped:
            print(f"- {s['trial']}: {s['reason']}")
    if args.json_path:
        payload = {
            "identify": str(identify_dir), "raw": str(raw_dir), "recorded_dir": str(recorded),
            "settings": {"max_lag_s": args.max_lag_s, "lowpass_hz": args.lowpass_hz,
                         "reference_rate_hz": args.reference_rate_hz, "fingertip": args.fingertip},
            "summary": [{k: _finite(v) for k, v in r.items()} for r in summary.to_dict("records")],
            "trials": [{k: _finite(v) for k, v in r.items()} for r in trials.to_dict("records")],
            "not_compared": skipped,
        }
        args.json_path.parent.mkdir(parents=True, exist_ok=True)
        args.json_path.write_text(json.dumps(payload, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
