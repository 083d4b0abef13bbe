"""The synth stage end to end: files, truth, determinism, bad input, Rerun, keyed datasets."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_allclose

from pipeline.core.artifacts.raw import read_manifest, read_subject_trials, read_truth_joints, read_truth_subjects
from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
from pipeline.core.markers.models import CHEST_LAYOUT_MM, PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.markers.rigid import kabsch_frames, to_body_frame
from pipeline.core.runs import rrlog
from pipeline.core.runs.store import OUTPUT_FILE
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.stages.synth.formats import write_c3d
from testkit.pipeline_helpers import compose_config, data_overrides, run_stage
from tests.conftest import TinyDataset

MARKER_COLUMNS = ["subject", "task", "rep", "frame", "time_s", "marker", "x_mm", "y_mm", "z_mm"]


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_writes_markers_truth_and_manifest(tiny_dataset: TinyDataset) -> None:
    raw = tiny_dataset.raw_dir
    markers = pq.read_table(raw / "markers.parquet")
    assert markers.column_names[: len(MARKER_COLUMNS)] == MARKER_COLUMNS
    manifest = read_manifest(raw)
    assert manifest["subjects"] == [1, 2] and manifest["tasks"] == [1, 6, 12] and manifest["reps"] == 2
    assert len(manifest["arm_markers"]) == 16 and len(manifest["chest_markers"]) == 4
    assert manifest["n_trials"] == 12
    assert markers.num_rows == manifest["n_frames"] * 20
    truth = read_truth_joints(raw)
    assert truth.column_names == ["subject", "task", "rep", "frame", "time_s"] + [f"q{i}" for i in range(1, 8)]
    assert truth.num_rows == manifest["n_frames"]
    subjects = read_truth_subjects(raw).to_pandas()
    assert list(subjects.columns) == ["subject", *PARAM_NAMES]
    assert subjects["l_ua_mm"].between(260, 340).all() and subjects["l_fa_mm"].between(220, 290).all()
    assert (raw / "truth").is_dir() and not (raw / "joints").exists()


def test_markers_follow_the_model_with_the_configured_noise(tiny_dataset: TinyDataset) -> None:
    raw = tiny_dataset.raw_dir
    truth = read_truth_joints(raw).to_pandas()
    params = read_truth_subjects(raw).to_pandas().set_index("subject")
    model = RigidSupportMarkerModel()
    residuals, distance_errors = [], []
    for trial in read_subject_trials(raw, 1):
        q = truth.query(f"subject == 1 and task == {trial.task} and rep == {trial.rep}")[
            [f"q{i}" for i in range(1, 8)]].to_numpy()
        predicted = model.predict(q, params.loc[1].to_numpy())
        R, o = kabsch_frames(trial.markers_mm[:, 16:], CHEST_LAYOUT_MM)
        residuals.append((to_body_frame(trial.markers_mm[:, :16], R, o) - predicted).reshape(-1))
        # Distances within a rigid support see the marker noise alone: sd = sqrt(2) * noise.
        for sl in model.support_slices.values():
            m = trial.markers_mm[:, sl]
            d_meas = np.linalg.norm(m[:, :, None] - m[:, None, :], axis=-1)
            d_true = np.linalg.norm(predicted[:, sl][:, :, None] - predicted[:, sl][:, None, :], axis=-1)
            iu = np.triu_indices(m.shape[1], 1)
            distance_errors.append((d_meas - d_true)[:, iu[0], iu[1]].ravel())
    d = np.concatenate(distance_errors)
    d = d[np.isfinite(d)]
    assert np.sqrt(2) * 0.5 * 0.9 < d.std() < np.sqrt(2) * 0.5 * 1.1
    r = np.concatenate(residuals)
    r = r[np.isfinite(r)]
    # In the chest-plate frame the plate fit's own noise adds a rigid misalignment (lever ~0.6 m).
    assert r.std() < 2.5 and abs(r.mean()) < 0.3


def test_chest_plate_moves_and_occlusions_hit_the_hand_most(tiny_dataset: TinyDataset) -> None:
    trials = read_subject_trials(tiny_dataset.raw_dir, 2)
    chest = np.concatenate([t.markers_mm[:, 16:] for t in trials])
    centre = np.nanmean(chest, axis=1)
    assert np.nanstd(centre, axis=0).max() > 1.0  # mm of trunk sway
    missing = np.concatenate([np.isnan(t.markers_mm[..., 0]) for t in trials])
    arm_rate, hand_rate = missing[:, :12].mean(), missing[:, 12:16].mean()
    assert 0 < arm_rate < hand_rate
    # Gaps are runs, not scattered samples.
    col = missing[:, 12]
    runs = np.flatnonzero(np.diff(col.astype(int)) == 1).size
    assert runs < col.sum()


def test_same_seed_same_bytes_other_seed_other_data(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    small = ["dataset.subjects=[2]", "dataset.tasks=[6]", "dataset.reps=1", "rerun=off"]
    _, ca = run_stage("synth", data_overrides(a) + small, a / "run")
    _, cb = run_stage("synth", data_overrides(b) + small, b / "run")
    _, cc = run_stage("synth", data_overrides(c) + small + ["dataset.seed=1"], c / "run")
    assert ca.raw_dir.name == cb.raw_dir.name != cc.raw_dir.name  # the key: the settings, not the place
    da, db, dc = (_digest(ctx.raw_dir) for ctx in (ca, cb, cc))
    assert da == db
    assert da["markers.parquet"] != dc["markers.parquet"]


def test_a_subject_does_not_depend_on_the_others(tiny_dataset: TinyDataset, tmp_path: Path) -> None:
    alone = ["dataset.subjects=[2]", "dataset.tasks=[1,6,12]", "dataset.reps=2", "rerun=off"]
    _, ctx = run_stage("synth", data_overrides(tmp_path) + alone, tmp_path / "run")
    ours = pq.read_table(ctx.raw_dir / "markers.parquet").to_pandas()
    full = pq.read_table(tiny_dataset.raw_dir / "markers.parquet", filters=[("subject", "=", 2)]).to_pandas()
    assert_allclose(ours[["x_mm", "y_mm", "z_mm"]].to_numpy(), full[["x_mm", "y_mm", "z_mm"]].to_numpy())


def test_rerun_recording_holds_markers_skeleton_and_joint_angles(tiny_dataset: TinyDataset) -> None:
    path = tiny_dataset.run_dir / "synth.rrd"
    entities = rrlog.recording_entities(path)
    trial = rrlog.trial_entity(1, 1, 1, stage="synth")
    assert trial == "synth/s01/t01/r1"
    assert f"/{trial}/markers/arm" in entities
    assert f"/{trial}/markers/chest" in entities
    assert f"/{trial}/skeleton" in entities
    assert all(f"/{trial}/joints_true/q{i}" in entities for i in range(1, 8))
    sampled = {e.split("/markers")[0] for e in entities if e.endswith("/markers/arm")}
    assert len(sampled) == 4  # rerun.sample_size
    n_frames = read_truth_joints(tiny_dataset.raw_dir).to_pandas().query("subject == 1 and task == 1 and rep == 1")
    # One row per frame (send_columns), plus the clear when the trial ends.
    assert entities[f"/{trial}/markers/arm"] == len(n_frames) + 1
    assert entities[f"/{trial}/joints_true/q4"] == len(n_frames)
    static = rrlog.stored_components(path)
    assert [rrlog.unpack_rgb(static[f"/{trial}/joints_true/q{i}"]["SeriesLines:colors"][0]) for i in range(1, 8)] \
        == [rrlog.JOINT_COLORS[f"q{i}"] for i in range(1, 8)]
    (selection,) = rrlog.stored_components(path, "blueprint")["/time_panel"]["TimePanelBlueprint:time_selection"]
    assert selection["max"] == round(1e9 * (len(n_frames) - 1) / 100.0)  # the first trial's frames at 100 Hz


def test_rerun_all_logs_every_trial(tmp_path: Path) -> None:
    small = ["dataset.subjects=1", "dataset.tasks=[1,2]", "dataset.reps=2", "rerun=all"]
    _, ctx = run_stage("synth", data_overrides(tmp_path) + small, tmp_path / "run")
    entities = rrlog.recording_entities(ctx.run_dir / "synth.rrd")
    assert len([e for e in entities if e.endswith("/markers/arm")]) == 4


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("dataset.tasks=[1,31]", r"unknown task id\(s\) \[31\]"),
        ("dataset.subjects=[0,1]", r"invalid id\(s\) \[0\]"),
        ("synth.noise_mm=-0.1", "synth.noise_mm must be >= 0"),
        ("dataset.tasks=[]", "dataset.tasks is empty"),
        ("dataset.subjects=[]", "dataset.subjects is an empty list"),
        ("dataset.reps=0", "dataset.reps must be >= 1"),
    ],
)
def test_bad_selection_fails_at_start_up(tmp_path: Path, override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        run_stage("synth", data_overrides(tmp_path) + [override], tmp_path / "run")
    assert not (tmp_path / "raw").exists()


SMALL = ["dataset.subjects=1", "dataset.tasks=[1]", "dataset.reps=1", "rerun=off"]


def test_an_edited_task_script_file_is_another_dataset(tmp_path: Path) -> None:
    """synth.motion.scripts_file is a path: the dataset's settings (and the key of every stage after it) hold the
    file's content, so the dataset made from the old scripts is not reused: the edited scripts get a key of their
    own."""
    from pipeline import runner
    from pipeline.config import resolve_config
    from pipeline.core.runs.context import RunContext
    from testkit.pipeline_helpers import REPO

    scripts = tmp_path / "tasks.yaml"
    scripts.write_text((REPO / "conf/synth/tasks.yaml").read_text())
    overrides = data_overrides(tmp_path) + ["dataset.subjects=1", "dataset.tasks=[1]", "dataset.reps=1", "rerun=off",
                                            f"synth.motion.scripts_file={scripts}"]

    def synth_key() -> str:
        cfg = resolve_config(compose_config(["+stage=synth", *overrides]))
        return runner.stage_outputs(cfg, RunContext.from_config(cfg, tmp_path / "run"), ["synth"])["synth"].key

    _, ctx = run_stage("synth", overrides, tmp_path / "r1")
    before, made = synth_key(), read_manifest(ctx.raw_dir)["settings"]["task_files_sha256"]
    assert made["scripts_file"] == hashlib.sha256(scripts.read_bytes()).hexdigest()
    scripts.write_text(scripts.read_text().replace("duration_s: 1.0", "duration_s: 1.1", 1))
    assert synth_key() != before
    _, again = run_stage("synth", overrides, tmp_path / "r2")
    assert again.raw_dir.name == synth_key() != ctx.raw_dir.name and ctx.raw_dir.is_dir()  # both kept


def test_the_same_settings_reuse_the_dataset_and_other_settings_keep_both(tmp_path: Path, caplog) -> None:
    caplog.set_level(logging.INFO, logger="pipeline.runner")
    small = data_overrides(tmp_path) + SMALL
    _, first = run_stage("synth", small, tmp_path / "r1")
    home = tmp_path / "raw" / "tiny"
    assert first.raw_dir.parent == home and (first.raw_dir / OUTPUT_FILE).is_file()
    before = _digest(first.raw_dir)
    _, again = run_stage("synth", small, tmp_path / "r2")
    assert again.raw_dir == first.raw_dir
    assert f"stage synth: cached, key {first.raw_dir.name}" in caplog.text
    record = json.loads((tmp_path / "r2" / "outputs.json").read_text())["synth"]
    assert record == {"key": first.raw_dir.name, "folder": str(first.raw_dir), "alias": str(home / "latest"),
                      "status": "cached"}
    _, other = run_stage("synth", small + ["dataset.seed=5"], tmp_path / "r3")
    assert other.raw_dir.parent == home and other.raw_dir != first.raw_dir
    assert (read_manifest(other.raw_dir)["settings"]["seed"] == 5
            and read_manifest(first.raw_dir)["settings"]["seed"] == 0)
    assert _digest(first.raw_dir) == before  # kept, untouched
    assert sorted(p.name for p in home.iterdir()) == sorted([first.raw_dir.name, other.raw_dir.name, "latest"])
    assert (home / "latest").resolve() == other.raw_dir  # the alias: the newest
    caplog.clear()
    run_stage("synth", small + ["cache.force=[synth]"], tmp_path / "r4")  # recomputes the key: the same bytes
    assert "stage synth done" in caplog.text and "cached" not in caplog.text
    assert _digest(first.raw_dir) == before and (home / "latest").resolve() == first.raw_dir
    assert not [p for p in home.iterdir() if p.name.startswith(".")]  # no temporary, no resume folder left


def test_a_truncated_file_of_a_cached_dataset_is_regenerated(tmp_path: Path, caplog) -> None:
    """Each Parquet file of the raw dataset has a manifest: a damaged cached dataset is made again, not read."""
    small = data_overrides(tmp_path) + SMALL
    _, first = run_stage("synth", small, tmp_path / "r1")
    assert {p.name for p in first.raw_dir.rglob("*.manifest.json")} == {
        "markers.parquet.manifest.json", "joints.parquet.manifest.json", "subjects.parquet.manifest.json"}
    before = _digest(first.raw_dir)
    markers = first.raw_dir / "markers.parquet"
    markers.write_bytes(markers.read_bytes()[: markers.stat().st_size // 2])
    caplog.set_level(logging.INFO, logger="pipeline.runner")
    _, again = run_stage("synth", small, tmp_path / "r2")
    assert again.raw_dir == first.raw_dir
    assert (f"stage synth: the cached output {first.raw_dir} is damaged" in caplog.text
            and "cannot be read" in caplog.text)
    after = _digest(again.raw_dir)
    assert {k: v for k, v in after.items() if k != OUTPUT_FILE} == {k: v for k, v in before.items() if k != OUTPUT_FILE}


def test_a_dataset_of_the_unkeyed_layout_is_moved_aside_not_deleted(tmp_path: Path, caplog) -> None:
    old = tmp_path / "raw" / "tiny"
    (old / "truth").mkdir(parents=True)
    (old / "manifest.json").write_text('{"format": "pipeline-raw/1"}\n')
    (old / "markers.parquet").write_bytes(b"the old dataset")
    caplog.set_level(logging.WARNING, logger="pipeline.runner")
    _, ctx = run_stage("synth", data_overrides(tmp_path) + SMALL, tmp_path / "run")
    aside = tmp_path / "raw" / "tiny.unkeyed"
    assert (aside / "markers.parquet").read_bytes() == b"the old dataset" and (aside / "truth").is_dir()
    assert ctx.raw_dir.parent == old and read_manifest(ctx.raw_dir)["n_trials"] == 1
    assert sorted(p.name for p in old.iterdir()) == sorted([ctx.raw_dir.name, "latest"])
    assert f"{old} held a raw dataset of the layout before keyed folders; moved it to {aside}" in caplog.text


PHASE_SPACE = load_markerset(MARKERSET_DIR / "phase_space.yaml")


def _write_recording(path: Path, seed: int) -> None:
    """A small Phase Space C3D: 20 frames of every label, the arm's spread over a few hundred mm, the chest
    plate upright (the import checks the lab's up axis on it).

    Its size does not depend on seed.
    """
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    markers = rng.uniform(-300.0, 300.0, (20, len(PHASE_SPACE.trial_markers), 3))
    markers[:, len(PHASE_SPACE.arm_markers):] = CHEST_LAYOUT_MM + rng.normal(0.0, 0.5, (20, len(CHEST_LAYOUT_MM), 3))
    write_c3d(path, 100.0, PHASE_SPACE.trial_markers, markers)


def test_a_recorded_dataset_gets_another_key_when_a_recording_changes(tmp_path: Path) -> None:
    folder = tmp_path / "lab"
    recording = folder / "S01" / "S01_T09_R1.c3d"
    _write_recording(recording, seed=1)
    overrides = data_overrides(tmp_path, name="lab") + [
        "dataset.source=recorded", "dataset.markerset=phase_space", f"dataset.recorded_dir={folder}",
        "dataset.subjects=[1]", "dataset.tasks=[9]", "dataset.reps=1", "rerun=off",
    ]
    _, first = run_stage("synth", overrides, tmp_path / "r1")
    size = recording.stat().st_size
    files = read_manifest(first.raw_dir)["settings"]["files"]
    assert files == {
        "S01/S01_T09_R1.c3d": {"bytes": size, "sha256": hashlib.sha256(recording.read_bytes()).hexdigest()},
    }
    _, same = run_stage("synth", overrides, tmp_path / "r2")
    assert same.raw_dir == first.raw_dir
    _write_recording(recording, seed=2)  # new content, same size
    assert recording.stat().st_size == size
    _, changed = run_stage("synth", overrides, tmp_path / "r3")
    assert changed.raw_dir != first.raw_dir and changed.raw_dir.parent == first.raw_dir.parent
    a = pq.read_table(first.raw_dir / "markers.parquet")["x_mm"].to_numpy()
    b = pq.read_table(changed.raw_dir / "markers.parquet")["x_mm"].to_numpy()
    assert a.shape == b.shape and not np.array_equal(a, b)  # both datasets kept, each its own recordings


def test_config_types_are_checked_by_the_schema() -> None:
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="dataset.reps=many"):
        compose_config(["dataset.reps=many"])
