"""The synthetic dataset as C3D and TRC (synth.export=c3d, trc), imported back through phase_space.yaml.

Importing either export with the Phase Space marker-set file must give the
same joint angles as the synthetic path: the recorded path is then the
synthetic path with its own reader, marker-set file and marker model.
"""

from __future__ import annotations

import json

import ezc3d
import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.core.artifacts.raw import read_manifest, read_subject_trials
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.stages.synth.formats import read_recording
from testkit.pipeline_helpers import data_overrides, run_stage

SELECTION = ["dataset.subjects=2", "dataset.tasks=[9,12]", "dataset.reps=1", "rerun=off"]
FORMATS = ("c3d", "trc")
EXPORTED = ["S01/S01_T09_R1", "S01/S01_T12_R1", "S02/S02_T09_R1", "S02/S02_T12_R1"]


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Synth + calibrate + identify on a 2 x 2 x 1 synthetic dataset exported as C3D and TRC, then on each import."""
    root = tmp_path_factory.mktemp("export")
    synthetic = data_overrides(root, name="synthetic-export") + SELECTION
    out: dict = {}
    for fmt in FORMATS:  # one dataset (the export is not part of its key), both exports added to its folder
        _, out["synthetic"] = run_stage("synth", [*synthetic, f"synth.export={fmt}"], root / f"run-syn-synth-{fmt}")
    for stage in ("calibrate", "identify"):
        _, out["synthetic"] = run_stage(stage, synthetic, root / f"run-syn-{stage}")
    for fmt in FORMATS:
        export = out["synthetic"].raw_dir / fmt
        recorded = data_overrides(root, name=f"imported-{fmt}") + SELECTION + [
            "dataset.source=recorded", "dataset.markerset=phase_space", f"dataset.recorded_dir={export}",
        ]
        for stage in ("synth", "calibrate", "identify"):
            _, out[fmt] = run_stage(stage, recorded, root / f"run-rec-{fmt}-{stage}")
        out[f"export-{fmt}"] = export
    return out


@pytest.mark.parametrize("fmt", FORMATS)
def test_one_file_per_trial_and_its_record(round_trip: dict, fmt: str) -> None:
    export = round_trip[f"export-{fmt}"]
    files = sorted(p.relative_to(export).as_posix() for p in export.rglob(f"*.{fmt}"))
    assert files == [f"{name}.{fmt}" for name in EXPORTED]
    record = json.loads((export / "export.json").read_text())
    assert record["n_trials"] == 4 and record["format"] == f"pipeline-{fmt}-export/1"
    assert record["naming"] == f"S01/S01_T09_R1.{fmt}"


def test_c3d_in_mm_with_occlusions_invalid(round_trip: dict) -> None:
    raw_dir, export = round_trip["synthetic"].raw_dir, round_trip["export-c3d"]
    trial = read_subject_trials(raw_dir, 2, [12])[0]
    c3d = ezc3d.c3d(str(export / "S02" / "S02_T12_R1.c3d"))
    point = c3d["parameters"]["POINT"]
    assert point["UNITS"]["value"] == ["mm"] and point["RATE"]["value"][0] == 100.0
    assert tuple(point["LABELS"]["value"]) == trial.marker_names
    occluded = np.isnan(trial.markers_mm).any(axis=2)  # (n_frames, n_markers)
    assert occluded.any()
    residuals = c3d["data"]["meta_points"]["residuals"][0].T
    np.testing.assert_array_equal(residuals < 0, occluded)
    xyz = c3d["data"]["points"][:3].transpose(2, 1, 0)
    np.testing.assert_array_equal(xyz[~occluded], trial.markers_mm[~occluded])


def test_trc_in_mm_with_occlusions_as_empty_cells(round_trip: dict) -> None:
    raw_dir, export = round_trip["synthetic"].raw_dir, round_trip["export-trc"]
    trial = read_subject_trials(raw_dir, 2, [12])[0]
    path = export / "S02" / "S02_T12_R1.trc"
    lines = path.read_text().split("\n")
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))
    assert header["Units"] == "mm" and float(header["DataRate"]) == 100.0
    assert int(header["NumFrames"]) == trial.markers_mm.shape[0]
    assert tuple(c for c in lines[3].split("\t")[2:] if c) == trial.marker_names
    occluded = np.isnan(trial.markers_mm).any(axis=2)
    assert occluded.any()
    frame, marker = np.argwhere(occluded)[0]
    cells = lines[6 + frame].split("\t")  # data from line 7
    assert cells[2 + 3 * marker : 5 + 3 * marker] == ["", "", ""]
    read = read_recording(path)
    assert read.marker_names == trial.marker_names and read.rate_hz == 100.0
    np.testing.assert_array_equal(np.isnan(read.markers_mm).any(axis=2), occluded)
    np.testing.assert_array_equal(read.markers_mm[~occluded].astype(np.float32), trial.markers_mm[~occluded])


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_import_holds_the_same_markers(round_trip: dict, fmt: str) -> None:
    ours, theirs = round_trip["synthetic"].raw_dir, round_trip[fmt].raw_dir
    manifest = read_manifest(theirs)
    assert manifest["source"] == "recorded" and manifest["marker_set"]["name"] == "phase_space"
    assert manifest["arm_markers"] == read_manifest(ours)["arm_markers"]
    assert not (theirs / "static.parquet").exists()  # the rigid supports need no static trial
    a, b = pq.read_table(ours / "markers.parquet"), pq.read_table(theirs / "markers.parquet")
    assert (a.schema.equals(b.schema)
            and a.drop_columns(["x_mm", "y_mm", "z_mm"]).equals(b.drop_columns(["x_mm", "y_mm", "z_mm"])))
    for axis in ("x_mm", "y_mm", "z_mm"):  # float32 as stored; NaN where occluded
        np.testing.assert_array_equal(a[axis].to_numpy(zero_copy_only=False), b[axis].to_numpy(zero_copy_only=False))


@pytest.mark.parametrize("fmt", FORMATS)
def test_imported_export_gives_the_synthetic_joints(round_trip: dict, fmt: str) -> None:
    columns = ["subject", "task", "rep", "frame", *JOINT_COLUMNS]
    ours = pq.read_table(round_trip["synthetic"].stage_dir("identify") / "joints").to_pandas()[columns]
    theirs = pq.read_table(round_trip[fmt].stage_dir("identify") / "joints").to_pandas()[columns]
    assert len(ours) == len(theirs) > 0
    np.testing.assert_array_equal(ours[columns[:4]].to_numpy(), theirs[columns[:4]].to_numpy())
    assert np.abs(ours[list(JOINT_COLUMNS)].to_numpy() - theirs[list(JOINT_COLUMNS)].to_numpy()).max() <= 1e-9
    cal_ours = pq.read_table(round_trip["synthetic"].stage_dir("calibrate") / "calibration.parquet").to_pandas()
    cal_theirs = pq.read_table(round_trip[fmt].stage_dir("calibrate") / "calibration.parquet").to_pandas()
    np.testing.assert_allclose(cal_theirs.l_ua_mm, cal_ours.l_ua_mm, rtol=0, atol=1e-9)


def test_a_y_up_trc_export_reads_back_with_its_markerset(tmp_path) -> None:
    """``synth.export_up=+y`` writes an OpenSim-style lab (y up, x forward) and the marker-set file that declares it;
    importing the folder with that file gives back the dataset's markers, bit for bit."""
    from pipeline.core.markers.lab_axes import lab_rotation

    small = ["dataset.subjects=1", "dataset.tasks=[9]", "dataset.reps=1", "rerun=off"]
    synthetic = data_overrides(tmp_path, name="synthetic-y-up") + small
    _, ctx = run_stage("synth", [*synthetic, "synth.export=trc", "synth.export_up=+y"], tmp_path / "run-export")
    export = ctx.raw_dir / "trc-up+y"
    assert json.loads((export / "export.json").read_text())["up"] == "+y"
    assert not (ctx.raw_dir / "trc").exists()  # the Z-up export is another folder
    ours = read_subject_trials(ctx.raw_dir, 1, [9])[0]
    theirs = read_recording(export / "S01" / "S01_T09_R1.trc")
    np.testing.assert_array_equal(theirs.markers_mm.astype(np.float32),
                                  np.einsum("ij,nmj->nmi", lab_rotation("+y").T, ours.markers_mm).astype(np.float32))
    recorded = data_overrides(tmp_path, name="imported-y-up") + small + [
        "dataset.source=recorded", f"dataset.markerset={export / 'markerset.yaml'}", f"dataset.recorded_dir={export}"]
    _, imported = run_stage("synth", recorded, tmp_path / "run-import")
    assert read_manifest(imported.raw_dir)["lab"]["up"] == "+y"
    a, b = pq.read_table(ctx.raw_dir / "markers.parquet"), pq.read_table(imported.raw_dir / "markers.parquet")
    xyz = ["x_mm", "y_mm", "z_mm"]
    assert a.schema.equals(b.schema) and a.drop_columns(xyz).equals(b.drop_columns(xyz))
    for axis in xyz:
        np.testing.assert_array_equal(a[axis].to_numpy(zero_copy_only=False), b[axis].to_numpy(zero_copy_only=False))


def test_export_up_needs_an_export(tmp_path) -> None:
    from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up

    with pytest.raises(STARTUP_ERRORS, match=r"synth.export_up.*give synth.export=c3d or trc"):
        check_start_up("synth", [*data_overrides(tmp_path), "synth.export_up=+y"])
    with pytest.raises(STARTUP_ERRORS, match=r"synth.export_up.*must be one of"):
        check_start_up("synth", [*data_overrides(tmp_path), "synth.export=trc", "synth.export_up=up"])
