"""The dry run (``python -m pipeline.markerset check``) on synthetic lab folders.

:mod:`testkit.cluster_lab` writes a skin-cluster lab's C3D trials and static
trials (in any lab axes); the tests add the files a lab's folder holds beside
its recordings (a database's angle files, the other arm's trials, notes,
files that fit no pattern), take markers out or gap them, and check what the
dry run lists, and that where it says the import stops, the import stops
with the same message.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pipeline.core.markers.markerset import MarkerSet
from pipeline.core.vocabulary.errors import PipelineError
from pipeline.markerset.__main__ import main
from pipeline.markerset.check import dry_run
from testkit.cluster_lab import write_cluster_lab
from testkit.pipeline_helpers import check_start_up, data_overrides, run_stage
from testkit.recordings import rewrite_folder, rewrite_recording
from tests.markerset.conftest import lab_markerset


def test_the_files_matched_and_ignored_and_why(lab: tuple[Path, MarkerSet]) -> None:
    folder, mset = lab
    run = dry_run(folder, mset)
    doc = run.to_dict()
    matched = {m["file"]: m for m in doc["matched"]}
    assert {f for f, m in matched.items() if m["kind"] == "trial"} == {
        f"P0{s}_{t}_{r}.c3d" for s in (1, 2) for t in ("reach", "drink") for r in (1, 2)}
    assert {f for f, m in matched.items() if m["kind"] == "static"} == {"P01_static.c3d", "P02_static.c3d"}
    assert (matched["P02_drink_2.c3d"]["subject"], matched["P02_drink_2.c3d"]["task"],
            matched["P02_drink_2.c3d"]["rep"]) == (2, 12, 2)
    ignored = {i["file"]: (i["reason"], i["rule"]) for i in doc["ignored"]}
    assert ignored == {
        "P01_reach_1angles.csv": ("files.ignore", "files.ignore[0] 'angles\\\\.csv$'"),
        "P01_reach_1L.c3d": ("files.keep", "files.keep.side: '' (this file: 'L')"),
        "notes/session.txt": ("not a recording", "suffix '.txt': the readers take .csv, .c3d, .trc"),
    }
    assert run.ok and doc["error"] is None


def test_visible_shares_and_roles_found(lab: tuple[Path, MarkerSet]) -> None:
    folder, mset = lab
    doc = dry_run(folder, mset).to_dict()
    matched = {m["file"]: m for m in doc["matched"]}
    gappy = matched["P02_drink_2.c3d"]["visible"]
    assert gappy["upper_arm_2"] == pytest.approx(0.75)
    assert set(gappy) == set(mset.static_markers)
    assert all(v == 1.0 for n, v in gappy.items() if n != "upper_arm_2")
    assert all(v == 1.0 for v in matched["P01_reach_1.c3d"]["visible"].values())
    roles = {r["role"]: r for r in matched["P01_static.c3d"]["roles"]}
    assert roles["trunk.right_acromion"]["found"] == ["RSHO1", "RSHO2", "RSHO3"]
    assert roles["landmarks.greater_tubercle"] == {"role": "landmarks.greater_tubercle", "labels": ["RGT"],
                                                   "found": ["RGT"], "missing": [], "needed": True}
    # With static trials the movement trials need no landmarks.
    trial_roles = {r["role"]: r for r in matched["P01_reach_1.c3d"]["roles"]}
    assert not trial_roles["landmarks.greater_tubercle"]["needed"]
    assert trial_roles["segments.hand"]["needed"]


def test_the_lab_axes_and_the_selection(lab: tuple[Path, MarkerSet]) -> None:
    folder, mset = lab
    run = dry_run(folder, mset, subjects=[2], tasks=[12], reps=2)
    doc = run.to_dict()
    assert doc["selection"]["defaults"] == []
    assert [(t["subject"], t["task"], t["rep"], t["file"]) for t in doc["selection"]["files"]["trials"]] == [
        (2, 12, 1, "P02_drink_1.c3d"), (2, 12, 2, "P02_drink_2.c3d")]
    assert doc["selection"]["files"]["statics"] == {"2": "P02_static.c3d"}
    lab_check = doc["lab_axes"]["subjects"]
    assert set(lab_check) == {"2"}  # the selected subjects only, as the import
    assert lab_check["2"]["ok"] and lab_check["2"]["trunk_axis"] == "+z" and lab_check["2"]["tilt_deg"] < 20
    assert lab_check["2"]["posture"] == "static trial" and lab_check["2"]["file"] == "P02_static.c3d"
    everything = dry_run(folder, mset)
    assert everything.defaults == ["subjects", "tasks", "reps"]
    assert (everything.subjects, everything.tasks, everything.reps) == ([1, 2], [9, 12], 2)
    assert everything.selection is not None and len(everything.selection.trials) == 8


def test_a_missing_role_marker_is_listed_and_fails_as_the_import(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", n_rest=100, n_move=100)
    rewrite_recording(folder / "P01_drink_1.c3d", drop=("forearm_3",))
    mset = lab_markerset(tmp_path)
    run = dry_run(folder, mset)
    roles = {r["role"]: r for r in next(m for m in run.to_dict()["matched"]
                                        if m["file"] == "P01_drink_1.c3d")["roles"]}
    assert roles["segments.forearm"]["missing"] == ["forearm_3"] and roles["segments.forearm"]["needed"]
    assert roles["segments.upper_arm"]["missing"] == []
    assert not run.ok and "forearm_3 (segments.forearm.markers)" in str(run.error)
    overrides = data_overrides(tmp_path) + ["dataset.source=recorded", f"dataset.recorded_dir={folder}",
                                            f"dataset.markerset={mset.source}", "dataset.subjects=[1]",
                                            "dataset.tasks=[9,12]", "dataset.reps=1"]
    with pytest.raises(PipelineError) as raised:
        check_start_up("synth", overrides)
    assert str(raised.value) == run.error


def test_a_file_of_no_pattern_stops_the_import(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", n_rest=100, n_move=100)
    shutil.copy(folder / "P01_reach_1.c3d", folder / "session1.c3d")
    shutil.copy(folder / "P01_reach_1.c3d", folder / "P01_walk_1.c3d")
    run = dry_run(folder, lab_markerset(tmp_path))
    ignored = {i["file"]: i for i in run.to_dict()["ignored"]}
    assert ignored["session1.c3d"]["reason"] == "no pattern matched"
    assert ignored["session1.c3d"]["rule"].startswith("files.trial '^P(?P<subject>")
    assert ignored["P01_walk_1.c3d"]["reason"] == "unusable name"
    assert "task label 'walk' is not in the task map" in ignored["P01_walk_1.c3d"]["rule"]
    assert not run.ok and "cannot be imported: P01_walk_1.c3d" in str(run.error)


def test_y_up_data_declared_z_up_is_reported_and_fails_as_the_import(tmp_path: Path) -> None:
    z_up = write_cluster_lab(tmp_path / "z_up", n_rest=100, n_move=100)
    folder = rewrite_folder(z_up, tmp_path / "files", lab=("+y", "+x"))
    mset = lab_markerset(tmp_path, lab={"up": "+z"})
    out = tmp_path / "check.json"
    assert main(["check", str(folder), "--markerset", mset.source, "--json", str(out)]) == 1
    doc = json.loads(out.read_text())
    subject = doc["lab_axes"]["subjects"]["1"]
    assert not subject["ok"] and subject["trunk_axis"] == "+y" and subject["tilt_deg"] > 45
    assert "points along the lab's +y axis" in subject["error"] and doc["error"] == subject["error"]
    overrides = data_overrides(tmp_path, name="y_up") + [
        "dataset.source=recorded", f"dataset.recorded_dir={folder}", f"dataset.markerset={mset.source}",
        "dataset.subjects=[1]", "dataset.tasks=[9,12]", "dataset.reps=1"]
    with pytest.raises(PipelineError) as raised:
        run_stage("synth", overrides, tmp_path / "run")
    assert str(raised.value) == doc["error"]
    # Declared as it is, the same folder passes.
    right = lab_markerset(tmp_path, lab={"up": "+y"})
    assert dry_run(folder, right).lab[1]["ok"]


def test_without_static_trials_the_stillest_window_is_checked(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", static=False, n_rest=150, n_move=100)
    run = dry_run(folder, lab_markerset(tmp_path, static=False))
    assert run.ok, run.error
    row = run.lab[1]
    assert row["ok"] and row["posture"].startswith("stillest window, frames ")
    assert row["file"] in ("P01_reach_1.c3d", "P01_drink_1.c3d")
    # The movement trials now need the landmarks (the model is built from a window of them).
    roles = {r["role"]: r for r in run.role_rows(run.files[0])}
    assert roles["landmarks.greater_tubercle"]["needed"]


def test_two_files_for_one_trial_are_both_listed_and_stop_the_import(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", n_rest=100, n_move=100)
    (folder / "again").mkdir()
    shutil.copy(folder / "P01_reach_1.c3d", folder / "again" / "P01_reach_1.c3d")
    run = dry_run(folder, lab_markerset(tmp_path))
    twins = [m["file"] for m in run.to_dict()["matched"] if (m.get("task"), m.get("rep")) == (9, 1)]
    assert twins == ["P01_reach_1.c3d", "again/P01_reach_1.c3d"]
    assert not run.ok and "are trial (1, 9, 1): keep one" in str(run.error)


def test_a_combination_without_a_recording_is_listed_and_a_named_trial_is_taken(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", reps=2, n_rest=100, n_move=100)
    (folder / "P01_drink_2.c3d").unlink()
    mset = lab_markerset(tmp_path)
    run = dry_run(folder, mset)
    assert run.ok, run.error
    selection = run.to_dict()["selection"]["files"]
    assert selection["missing"] == [[1, 12, 2]]
    assert [(t["task"], t["rep"]) for t in selection["trials"]] == [(9, 1), (9, 2), (12, 1)]
    named = dry_run(folder, mset, named=[(1, 12, 1)])
    assert named.selection is not None and list(named.selection.trials) == [(1, 12, 1)]
    absent = dry_run(folder, mset, named=[(1, 12, 2)])
    assert not absent.ok and "dataset.trials names trial(s) (1, 12, 2)" in str(absent.error)
