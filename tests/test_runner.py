"""Runs addressed by their settings: the stage cache, aliases, damaged outputs, concurrent runs (raw datasets too)."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.core.artifacts.calibration import CALIBRATION_FILE
from pipeline.core.artifacts.joints import JOINTS_DIR
from pipeline.core.artifacts.normalized import NORMALIZED_FILE
from pipeline.core.io.files import read_json
from pipeline.core.runs import rrlog
from pipeline.core.runs.store import OUTPUT_FILE
from pipeline.core.vocabulary.errors import DataError
from testkit.identify_helpers import overrides_with
from testkit.pipeline_helpers import REPO, data_overrides, run_stage

PLAN_QUICK = ["plan.task=T1", "plan.obstacles=0", "plan.placement=on_free_path", "plan.variant=exact",
              "plan.figures=false"]


@pytest.fixture(scope="module")
def computed(tiny_dataset, tmp_path_factory):
    """calibrate..fpca on the tiny dataset in one processed folder; returns (overrides, run context)."""
    root = tmp_path_factory.mktemp("runs")
    overrides = [*overrides_with(tiny_dataset.overrides, processed=root / "processed"), "rerun=off",
                 "fpca.n_components=3"]
    for stage in ("calibrate", "identify", "normalize", "fpca"):
        _, ctx = run_stage(stage, overrides, root / f"run-{stage}")
    return overrides, ctx, root


def test_an_unchanged_rerun_reuses_every_output(computed, caplog) -> None:
    overrides, ctx, root = computed
    caplog.set_level(logging.INFO, logger="pipeline.runner")
    before = {s: ctx.stage_dir(s) for s in ("calibrate", "identify", "normalize", "fpca")}
    for stage in ("calibrate", "identify", "normalize", "fpca"):
        _, again = run_stage(stage, overrides, root / f"again-{stage}")
        assert again.stage_dir(stage) == before[stage]
        record = json.loads((root / f"again-{stage}" / "outputs.json").read_text())
        assert record[stage]["status"] == "cached" and record[stage]["key"] == before[stage].name
    assert f"stage fpca: cached, key {before['fpca'].name}" in caplog.text


def test_an_output_made_without_a_recording_is_remade_for_a_run_that_asks_for_one(computed, caplog) -> None:
    """The rerun settings are not in the key (later stages' keys do not change) but in output.json: calibrate made
    with rerun=off is recomputed into its own key for a rerun=sample run, which then gets its recording."""
    overrides, ctx, root = computed
    folder = ctx.stage_dir("calibrate")
    data = (folder / CALIBRATION_FILE).read_bytes()
    caplog.set_level(logging.INFO, logger="pipeline.runner")
    _, logged = run_stage("calibrate", [*overrides, "rerun=sample"], root / "run-logged")
    assert logged.stage_dir("calibrate") == folder and (folder / CALIBRATION_FILE).read_bytes() == data
    assert "was recorded with other rerun settings" in caplog.text
    record = json.loads((root / "run-logged" / "outputs.json").read_text())["calibrate"]
    assert record["status"] == "computed" and (root / "run-logged" / "calibrate.rrd").is_file()
    assert read_json(folder / OUTPUT_FILE)["rerun"]["enabled"] is True
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".tmp")]
    caplog.clear()
    _, again = run_stage("calibrate", [*overrides, "rerun=sample"], root / "run-logged-again")  # now it serves
    assert json.loads((root / "run-logged-again" / "outputs.json").read_text())["calibrate"]["status"] == "cached"
    _, off = run_stage("calibrate", overrides, root / "run-off-again")  # rerun=off asks for nothing: reused as it is
    assert json.loads((root / "run-off-again" / "outputs.json").read_text())["calibrate"]["status"] == "cached"
    _, downstream = run_stage("identify", overrides, root / "run-identify-after")
    assert downstream.stage_dir("identify") == ctx.stage_dir("identify")  # its key (and so its input's) unchanged


def test_other_fpca_settings_keep_both_bases_and_plan_reads_its_own(computed) -> None:
    overrides, ctx, root = computed
    _, four = run_stage("fpca", [*overrides, "fpca.n_components=4"], root / "run-fpca4")
    three_dir, four_dir = ctx.stage_dir("fpca"), four.stage_dir("fpca")
    assert three_dir != four_dir and (three_dir / OUTPUT_FILE).exists() and (four_dir / OUTPUT_FILE).exists()
    assert (ctx.processed_dir / "fpca" / "all").resolve() == four_dir  # the alias: the newest basis
    for n, folder in ((3, three_dir), (4, four_dir)):
        _, planned = run_stage("plan", [*overrides, f"fpca.n_components={n}", *PLAN_QUICK], root / f"run-plan{n}")
        made_by = read_json(planned.stage_dir("plan") / OUTPUT_FILE)
        assert made_by["inputs"] == {"fpca": folder.name}


def test_a_truncated_cached_file_is_recomputed(computed, caplog) -> None:
    overrides, ctx, root = computed
    path = ctx.stage_dir("normalize") / NORMALIZED_FILE
    original = path.read_bytes()
    path.write_bytes(original[: len(original) // 2])
    caplog.set_level(logging.WARNING, logger="pipeline.runner")
    run_stage("normalize", overrides, root / "run-repair")
    assert "is damaged" in caplog.text and NORMALIZED_FILE in caplog.text
    assert path.read_bytes() == original


def test_a_deleted_partition_is_a_clear_error_naming_it(computed, tmp_path) -> None:
    overrides, ctx, root = computed
    import shutil

    processed = tmp_path / "processed"
    shutil.copytree(ctx.processed_dir, processed / ctx.processed_dir.name, symlinks=True)
    local = overrides_with(overrides, processed=processed)
    identify_dir = processed / ctx.processed_dir.name / "identify" / ctx.stage_dir("identify").name
    (identify_dir / JOINTS_DIR / "subject-02.parquet").unlink()
    with pytest.raises(DataError, match=r"subject-02\.parquet.*missing.*\+stage=identify"):
        run_stage("normalize", [*local, "cache.force=[normalize]"], tmp_path / "run")


def _stamps(run_dir: Path) -> dict[str, tuple[str, str] | None]:
    """Each ``.rrd`` of a run folder (relative path) and its (application id, recording id)."""
    return {p.relative_to(run_dir).as_posix(): rrlog.recording_stamp(p) for p in sorted(run_dir.rglob("*.rrd"))}


def test_every_recording_of_a_run_carries_its_recording_id_cached_ones_too(tiny_dataset, tmp_path) -> None:
    """Cold, warm, one plan setting changed, and that again: each run's files open as one recording."""
    stages = "[synth,calibrate,identify,normalize,fpca,plan]"
    base = [*overrides_with(tiny_dataset.overrides, processed=tmp_path / "processed"), "fpca.n_components=3",
            *PLAN_QUICK]
    runs = {name: tmp_path / name for name in ("cold", "warm", "other", "other-again")}
    run_stage(stages, base, runs["cold"])
    cold_id = rrlog.current_recording_id()
    run_stage(stages, base, runs["warm"])
    assert rrlog.current_recording_id() == cold_id  # the same settings: the same recording
    run_stage(stages, [*base, "plan.rho=0.2"], runs["other"])
    other_id = rrlog.current_recording_id()
    run_stage(stages, [*base, "plan.rho=0.2"], runs["other-again"])
    assert other_id != cold_id and rrlog.current_recording_id() == other_id
    stamps = {name: _stamps(folder) for name, folder in runs.items()}
    names = set(stamps["cold"])
    assert {"synth.rrd", "calibrate.rrd", "identify.rrd", "normalize.rrd", "fpca.rrd"} <= names
    assert any(n.startswith("plan/") for n in names)
    for name, rid in (("cold", cold_id), ("warm", cold_id), ("other", other_id), ("other-again", other_id)):
        assert set(stamps[name]) == names, name
        assert set(stamps[name].values()) == {(rrlog.APPLICATION_ID, rid)}, name
    record = json.loads((runs["other"] / "outputs.json").read_text())
    assert record["fpca"]["status"] == "cached" and record["plan"]["status"] == "computed"
    for name in names:
        # The warm run links the cold run's files; a cached file of other settings is a stamped copy, the same data.
        if name != "synth.rrd":  # the cold run wrote synth's into its folder and kept a copy
            assert (runs["warm"] / name).stat().st_ino == (runs["cold"] / name).stat().st_ino, name
        assert (runs["other-again"] / name).stat().st_ino == (runs["other"] / name).stat().st_ino, name
        if not name.startswith("plan"):
            assert rrlog.recording_entities(runs["other"] / name) == rrlog.recording_entities(runs["cold"] / name), name
    assert all(stamp == (rrlog.APPLICATION_ID, cold_id) for stamp in _stamps(runs["cold"]).values())  # untouched


def test_two_synth_runs_with_different_settings_under_one_name(tmp_path: Path) -> None:
    """Started together (and a third with the second's settings): all succeed, each dataset is kept under its own key,
    the runs of the same settings share one, and each later stage reads the dataset of its own settings."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    common = [*data_overrides(tmp_path, name="shared"), "dataset.tasks=[1]", "dataset.reps=1", "rerun=off"]
    runs = {"one": 1, "two": 2, "two-again": 2}  # run name -> dataset.subjects
    procs = {name: subprocess.Popen([sys.executable, "-m", "pipeline", "+stage=synth", *common, f"dataset.subjects={n}",
                                     f"hydra.run.dir={tmp_path / name}"], cwd=REPO, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, n in runs.items()}
    results = {name: (p.wait(), p.stderr.read() + p.stdout.read()) for name, p in procs.items()}
    assert all(code == 0 for code, _ in results.values()), results
    folders = {name: Path(read_json(tmp_path / name / "outputs.json")["synth"]["folder"]) for name in runs}
    home = tmp_path / "raw" / "shared"
    assert folders["one"] != folders["two"] == folders["two-again"]  # same settings, same key: either may have won
    assert sorted(p.name for p in home.iterdir()) == sorted([folders["one"].name, folders["two"].name, "latest"])
    for name in ("one", "two"):
        manifest = read_json(folders[name] / "manifest.json")
        assert (folders[name] / OUTPUT_FILE).is_file() and manifest["subjects"] == list(range(1, runs[name] + 1))
        assert pq.read_table(folders[name] / "markers.parquet").num_rows == manifest["n_frames"] * 20
        assert read_json(folders[name] / OUTPUT_FILE)["settings"]["subjects"] == manifest["subjects"]
    assert (home / "latest").resolve() in (folders["one"], folders["two"])
    assert not list((tmp_path / "raw").rglob(".tmp-*"))
    for name in ("one", "two"):  # a later stage reads the dataset of its settings, whatever the alias says
        _, ctx = run_stage("calibrate", [*common, f"dataset.subjects={runs[name]}"], tmp_path / f"calibrate-{name}")
        assert ctx.raw_dir == folders[name]
        assert read_json(ctx.stage_dir("calibrate") / OUTPUT_FILE)["inputs"] == {"synth": folders[name].name}
        calibrated = pq.read_table(ctx.stage_dir("calibrate") / CALIBRATION_FILE)["subject"].to_pylist()
        assert calibrated == list(range(1, runs[name] + 1))
