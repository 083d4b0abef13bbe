"""evaluate groups by the dataset's task table: a lab's own tasks and classes, a task of no class grouped alone."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pandas as pd

from pipeline.config import resolve_config
from pipeline.core.vocabulary.tasks import TaskInfo, TaskTable
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.folds import Fold
from pipeline.stages.evaluate.protocol import (
    Group,
    HumanSegment,
    ModelSettings,
    evaluate_fold,
    segment_features,
    training_group,
)
from pipeline.stages.evaluate.report import class_table, task_lines
from testkit.human_segments import human_segments
from testkit.joint_curves import compose_config

LAB = TaskTable((TaskInfo(9, "pointing ahead", "intransitive"), TaskInfo(101, "pour water", "kitchen"),
                 TaskInfo(102, "push rim", None), TaskInfo(103, "wipe table", "kitchen"),
                 TaskInfo(104, "serve", None)))


def test_a_lab_task_falls_back_to_its_class_and_a_classless_one_to_all_tasks() -> None:
    counts = Counter({101: 1, 103: 3, 102: 1, 104: 5, 9: 1})
    assert training_group(101, "per_task", counts, 3, LAB) == Group("class", "kitchen")  # 1 + 3 kitchen trials
    assert training_group(103, "per_task", counts, 3, LAB) == Group("task", 103)
    # 102 and 104 have no class: never pooled with each other (6 trials) as if they were one.
    assert training_group(102, "per_task", counts, 3, LAB) == Group("all")
    assert Group("class", "kitchen").holds(TrialKey(1, 103, 1), LAB)
    assert not Group("class", "kitchen").holds(TrialKey(1, 102, 1), LAB)


def _segments(tasks: tuple[int, ...]) -> list[HumanSegment]:
    return human_segments((1, 2), tasks, reps=2)


def test_the_rows_carry_the_lab_classes_and_groups() -> None:
    segs = _segments((9, 101, 102, 103))
    cfg = resolve_config(compose_config(["+stage=evaluate", "evaluate.methods=[fpca_map,min_jerk]",
                                         "evaluate.n_components=2"]))
    settings = ModelSettings.from_config(cfg.evaluate, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, 0)
    n = len(segs) // 2
    fold = Fold(train=np.arange(n, 2 * n), test=np.arange(0, n), test_subjects=(1,))
    records = evaluate_fold(0, fold, segs, segment_features(segs, settings), {}, ("per_task",), settings, 3,
                            tasks=LAB).rows
    classes: dict[int, set] = {}
    for r in records:
        classes.setdefault(r["task"], set()).add(r["task_class"])
    assert classes == {9: {"intransitive"}, 101: {"kitchen"}, 102: {None}, 103: {"kitchen"}}  # None: no class
    rows = pd.DataFrame(records)
    groups = rows[rows.method == "fpca_map"].groupby("task").training_group.first()
    assert groups[101] == "class kitchen" and groups[102] == "all tasks" and groups[9] == "all tasks"
    table = class_table(rows, LAB)
    assert table[0] == ("| method | intransitive (n trials) | kitchen (n trials) | "
                        "task 102 push rim, no class (n trials) |")
    assert task_lines(rows, LAB) == ["- task 9: pointing ahead (intransitive), 2 trial(s)",
                                     "- task 101: pour water (kitchen), 2 trial(s)",
                                     "- task 102: push rim (no class), 2 trial(s)",
                                     "- task 103: wipe table (kitchen), 2 trial(s)"]
