"""A lab's own tasks and an uneven trial grid, from the import to the fpca and evaluate groups.

The lab records four tasks: the paper's task 9 (file label ``09``) and three of its own, two of a
class ``kitchen`` and one of no class, and not every repetition of every task. The recordings are
small C3D files; the joint angles of the later stages are made by hand (testkit.joint_curves), as
the grouping, not the identification, is under test.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pytest
import yaml

from pipeline.config import resolve_config
from pipeline.core.artifacts.calibration import write_calibration
from pipeline.core.artifacts.fpca import SCORES_FILE
from pipeline.core.artifacts.raw import read_manifest
from pipeline.core.artifacts.tasks import read_task_table
from pipeline.core.io.files import read_table
from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
from pipeline.core.markers.models import CHEST_LAYOUT_MM, PARAM_NAMES
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.stages.synth.formats import write_c3d
from testkit.joint_curves import compose_config, make_dataset
from testkit.pipeline_helpers import check_start_up, context_for, data_overrides, run_as, run_stage, write_stage_output

#: The lab's task map: file label -> task (the paper's task 9, and three of the lab's own).
LAB_TASKS = {
    "09": {"task": 9, "label": "pointing ahead"},
    "12": {"id": 101, "name": "pour water", "class": "kitchen"},
    "22": {"id": 103, "name": "wipe table", "class": "kitchen"},
    "25": {"id": 102, "name": "push rim", "class": None},
}
SUBJECTS, REPS = (1, 2), (1, 2)
#: The trials the lab did not record (subject, file label, rep): an uneven grid.
NOT_RECORDED = {(1, "12", 2), (2, "25", 1)}
MISSING = [[1, 101, 2], [2, 102, 1]]  # as the import reports them (subject, task id, rep)


def _lab_folder(root: Path) -> tuple[Path, Path]:
    """The lab's recordings (tiny Phase Space C3D files, arm markers at random) and its marker-set file."""
    doc = yaml.safe_load((MARKERSET_DIR / "phase_space.yaml").read_text())
    doc.update(name="lab", tasks=LAB_TASKS)
    markerset = root / "lab.yaml"
    markerset.write_text(yaml.safe_dump(doc, sort_keys=False))
    names = load_markerset(markerset).trial_markers
    folder = root / "recordings"
    rng = np.random.default_rng(0)
    for s in SUBJECTS:
        for label in LAB_TASKS:
            for r in REPS:
                if (s, label, r) not in NOT_RECORDED:
                    path = folder / f"S{s:02d}" / f"S{s:02d}_T{label}_R{r}.c3d"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    markers = rng.uniform(-300.0, 300.0, (5, len(names), 3))
                    # The chest plate upright: the import checks the lab's up axis on it.
                    chest = CHEST_LAYOUT_MM + rng.normal(0.0, 0.5, (5, len(CHEST_LAYOUT_MM), 3))
                    markers[:, -len(CHEST_LAYOUT_MM):] = chest
                    write_c3d(path, 100.0, names, markers)
    return folder, markerset


def _recorded(root: Path, folder: Path, markerset: Path, *extra: str) -> list[str]:
    return data_overrides(root, name="lab") + [
        "dataset.source=recorded", f"dataset.markerset={markerset}", f"dataset.recorded_dir={folder}",
        "dataset.subjects=[1,2]", "dataset.tasks=[9,101,102,103]", "dataset.reps=2", "rerun=off", *extra]


def _joints(table: pa.Table) -> pa.Table:
    """Hand-made identified joints for the trials the lab recorded, every frame measured."""
    drop = pc.is_in(pc.add(pc.multiply(pc.cast(table["subject"], pa.int32()), 1000),
                           pc.add(pc.multiply(pc.cast(table["task"], pa.int32()), 10),
                                  pc.cast(table["rep"], pa.int32()))),
                    value_set=pa.array([s * 1000 + t * 10 + r for s, t, r in MISSING], pa.int32()))
    table = table.filter(pc.invert(drop))
    n = table.num_rows
    return (table.append_column("n_markers", pa.array(np.full(n, 16, np.int8)))
            .append_column("quality_flags", pa.array(np.zeros(n, np.uint8)))
            .append_column("ok", pa.array(np.ones(n, bool))))


def _calibration_rows():
    rows = []
    for s in SUBJECTS:
        params = np.zeros(len(PARAM_NAMES))
        params[:5] = [300.0 + s, 260.0, 170.0, -60.0, 110.0]
        rows.append(SimpleNamespace(subject=s, params=params, at_bounds=[], residual_rms_mm=1.0, n_frames_used=10,
                                    n_residuals=100, n_outliers=0, nfev=5, status="ok"))
    return rows


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """The lab's recordings imported (the synth stage), with the warnings it logged."""
    root = tmp_path_factory.mktemp("lab-tasks")
    folder, markerset = _lab_folder(root)
    overrides = _recorded(root, folder, markerset)
    handler = _Records()
    logging.getLogger("pipeline.stages.synth.writer").addHandler(handler)
    try:
        _, imported = run_stage("synth", overrides, root / "run-synth")
    finally:
        logging.getLogger("pipeline.stages.synth.writer").removeHandler(handler)
    return SimpleNamespace(root=root, folder=folder, markerset=markerset, overrides=overrides, raw_dir=imported.raw_dir,
                           warnings=handler.messages)


@pytest.fixture(scope="module")
def analysed(lab) -> SimpleNamespace:
    """normalize and fpca (``dataset.task_class=kitchen``), then evaluate (every task), on hand-made joints."""
    from pipeline.core.artifacts.joints import write_joints_table

    later = [*lab.overrides, "fpca.n_components=3", "normalize.n_samples=50", "evaluate.folds=2",
             "evaluate.min_group_trials=3", "evaluate.n_components=2", "evaluate.figure_trials=0"]
    kitchen = resolve_config(compose_config(["+stage=fpca", *later, "dataset.task_class=kitchen"]))
    every = resolve_config(compose_config(["+stage=evaluate", *later]))
    ctx = context_for(kitchen, lab.root / "run-fpca")
    assert ctx.raw_dir == lab.raw_dir  # the same dataset's settings
    joints = _joints(make_dataset(seed=5, subjects=len(SUBJECTS), tasks=(9, 101, 102, 103), reps=len(REPS),
                                  noise_rad=2e-4))
    write_stage_output(ctx, "identify", lambda out: write_joints_table(out, joints))
    write_stage_output(ctx, "calibrate", lambda out: write_calibration(_calibration_rows(), out))
    for stage in ("normalize", "fpca"):
        ctx = run_as(kitchen, ctx, stage)
    run_as(every, context_for(every, lab.root / "run-evaluate"), "evaluate")
    return SimpleNamespace(cfg=kitchen, ctx=ctx, fpca_run=lab.root / "run-fpca",
                           evaluate_run=lab.root / "run-evaluate" / "evaluate")


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def test_the_import_takes_the_trials_that_exist_and_reports_the_others(lab) -> None:
    manifest = read_manifest(lab.raw_dir)
    assert manifest["missing_trials"] == MISSING
    assert manifest["n_trials"] == len(SUBJECTS) * len(LAB_TASKS) * len(REPS) - len(MISSING) == len(manifest["trials"])
    assert [1, 101, 1] in manifest["trials"] and [1, 101, 2] not in manifest["trials"]
    assert manifest["subjects"] == [1, 2] and manifest["tasks"] == [9, 101, 102, 103]
    markers = read_table(lab.raw_dir / "markers.parquet").to_pandas()
    assert sorted(markers.task.unique()) == [9, 101, 102, 103]  # the lab's own ids in the trial keys
    assert any("2 trial(s) of dataset.subjects x tasks x reps are not recorded" in m and "s01/t101/r2" in m
               and "s02/t102/r1" in m for m in lab.warnings), lab.warnings


def test_the_task_table_is_stored_with_the_dataset(lab) -> None:
    table = read_task_table(lab.raw_dir)
    assert [(t.id, t.name, t.task_class) for t in table.tasks] == [
        (9, "pointing ahead", "intransitive"), (101, "pour water", "kitchen"), (102, "push rim", None),
        (103, "wipe table", "kitchen")]
    # Later stages read it from the dataset: the marker-set file may be gone.
    assert json.loads((lab.raw_dir / "manifest.json").read_text())["task_table"][2] == {
        "task": 102, "name": "push rim", "class": None}


def test_a_named_trial_that_is_not_recorded_fails_naming_it(lab) -> None:
    with pytest.raises(ConfigError, match=r"dataset.trials names trial\(s\) \(1, 101, 2\) \(subject, task, rep\) that "
                                          r"dataset.recorded_dir=.*recordings does not record"):
        check_start_up("synth", [*lab.overrides, "dataset.trials=[[1,9,1],[1,101,2]]"])
    with pytest.raises(ConfigError, match=r"dataset.trials names trial\(s\) \(3, 9, 1\) \(subject, task, rep\) outside "
                                          r"dataset.subjects=\[1, 2\]"):
        check_start_up("synth", [*lab.overrides, "dataset.trials=[[3,9,1]]"])


def test_named_trials_are_imported_alone(lab) -> None:
    from pipeline.stages.synth import importer

    selection = importer.check_selection(lab.folder, load_markerset(lab.markerset), [1, 2], [9, 101, 102, 103], 2,
                                         [(2, 102, 2), (1, 101, 1), (2, 9, 1)])
    assert list(selection.trials) == [(1, 101, 1), (2, 9, 1), (2, 102, 2)] and selection.missing == ()
    with pytest.raises(ConfigError, match=r"subject\(s\) \[2\] of dataset.subjects have no trial .*dataset.trials "
                                          r"names none of their trials"):
        importer.check_selection(lab.folder, load_markerset(lab.markerset), [1, 2], [9, 101], 2, [(1, 9, 1)])


@pytest.mark.slow
def test_a_lab_class_selects_the_fpca_basis(analysed) -> None:
    scores = read_table(analysed.ctx.processed_dir / "fpca" / "class-kitchen" / SCORES_FILE).to_pandas()
    assert set(scores.task) == {101, 103}
    summary = json.loads((analysed.fpca_run / "fpca_summary.json").read_text())
    assert summary["selection"] == "class-kitchen"
    assert summary["task_table"] == [{"task": 101, "name": "pour water", "class": "kitchen", "n_trials": 3},
                                     {"task": 103, "name": "wipe table", "class": "kitchen", "n_trials": 4}]
    # The plan report says what the basis was fitted on, by the lab's names (from the scores and the raw table).
    from pipeline.core.artifacts.fpca import read_scores
    from pipeline.stages.plan.report import fitted_tasks

    counts = Counter(k.task for k in read_scores(analysed.ctx.stage_dir("fpca")).keys)
    line = fitted_tasks(counts, read_task_table(analysed.ctx.raw_dir))
    assert line == "task 101 pour water (kitchen): 3 trials; task 103 wipe table (kitchen): 4 trials"


@pytest.mark.slow
def test_evaluate_groups_by_the_lab_tasks_and_classes(analysed) -> None:
    res = pd.read_parquet(analysed.evaluate_run / "results.parquet")
    by_task = res.groupby("task").task_class.first()
    assert by_task[101] == by_task[103] == "kitchen" and by_task[9] == "intransitive" and pd.isna(by_task[102])
    learned = res[(res.method == "fpca_map") & (res.basis == "per_task")]
    groups = learned.groupby(["subject", "task"]).training_group.first()
    # Held-out subject 1 learns from subject 2: task 101 has 2 trials there (< 3), its class kitchen 4.
    assert groups[(1, 101)] == "class kitchen"
    # Task 102 has no class: from its own 1 trial straight to all tasks, never pooled as a class.
    assert groups[(1, 102)] == "all tasks"
    report = (analysed.evaluate_run / "report.md").read_text()
    header = next(line for line in report.splitlines() if line.startswith("| method | intransitive"))
    assert header == ("| method | intransitive (n trials) | kitchen (n trials) | "
                      "task 102 push rim, no class (n trials) |")
    assert "- task 101: pour water (kitchen), 3 trial(s)" in report
    assert "- task 102: push rim (no class), 3 trial(s)" in report
