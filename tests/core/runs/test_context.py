"""Selections and their tags (pipeline.core.runs.context)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.core.runs.context import selection_from_config, subject_ids, task_ids
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import TaskInfo, TaskTable, tasks_of_class


def _dataset(**kw) -> SimpleNamespace:
    base = {"name": "d", "subjects": 4, "tasks": list(range(1, 31)), "task_class": None, "exclude_subjects": []}
    base.update(kw)
    return SimpleNamespace(**base)


def test_counts_and_lists_of_subjects() -> None:
    assert subject_ids(3) == [1, 2, 3]
    assert subject_ids([5, 2]) == [2, 5]
    for bad, message in ((0, "at least 1"), ([], "empty"), ([1, 1], "twice"), ([0], "invalid"), (True, "count")):
        with pytest.raises(ConfigError, match=message):
            subject_ids(bad)
    assert subject_ids([np.int64(3), 1]) == [1, 3]
    for bad in ([1.5], [2.0], ["2"], [True]):  # int() would make 1.5 subject 1, under a key of its own
        with pytest.raises(ConfigError, match=r"dataset.subjects has non-integer id\(s\)"):
            subject_ids(bad)


def test_task_ids_are_the_papers_or_a_labs_own() -> None:
    assert task_ids([3, 1]) == [1, 3]
    assert task_ids([101, 9]) == [9, 101]  # a lab's own task: checked against its dataset, not Table 5
    with pytest.raises(ConfigError, match=r"unknown task id\(s\) \[0, 128\]: ids are 1-127"):
        task_ids([0, 1, 128])  # 0 is a static trial; the key column is int8
    with pytest.raises(ConfigError, match=r"dataset.tasks has non-integer id\(s\) \[1.5\]"):
        task_ids([1.5])


def test_a_lab_class_selects_the_lab_tasks_of_the_dataset_table() -> None:
    table = TaskTable((TaskInfo(9, "forward reaching", "intransitive"), TaskInfo(101, "pour water", "kitchen"),
                       TaskInfo(102, "push rim", None), TaskInfo(103, "wipe table", "kitchen")))
    sel = selection_from_config(_dataset(tasks=[9, 101, 102, 103], task_class="kitchen"), task_table=table)
    assert sel.tasks == (101, 103) and sel.tag == "class-kitchen"
    assert selection_from_config(_dataset(tasks=[9, 101, 102], task_class="intransitive"),
                                 task_table=table).tasks == (9,)
    # A task of no class is grouped alone: no class name selects it, and the error lists the classes there are.
    with pytest.raises(ConfigError,
                       match=r"dataset.task_class='unclassed' is not one of \('intransitive', 'kitchen'\)"):
        selection_from_config(_dataset(tasks=[102], task_class="unclassed"), task_table=table)
    with pytest.raises(ConfigError, match=r"dataset.task_class='kitchen' is not one of \('intransitive', 'transitive', "
                                          r"'tool_mediated'\)"):
        selection_from_config(_dataset(task_class="kitchen"))  # Table 5 without a table


def test_whole_dataset_is_tagged_all() -> None:
    sel = selection_from_config(_dataset(), available_subjects=[1, 2, 3, 4], available_tasks=list(range(1, 31)))
    assert sel.tag == "all" and sel.subjects == (1, 2, 3, 4) and len(sel.tasks) == 30


def test_class_exclusion_and_subsets_get_their_own_tags() -> None:
    sel = selection_from_config(_dataset(task_class="transitive", exclude_subjects=[3]))
    assert sel.tasks == tuple(tasks_of_class("transitive")) and sel.subjects == (1, 2, 4)
    assert sel.tag == "class-transitive_excl-s03"
    sub = selection_from_config(_dataset(subjects=[1, 2], tasks=[1, 12]), available_subjects=[1, 2, 3, 4],
                                available_tasks=list(range(1, 31)))
    assert sub.tag == "subj-1-2_tasks-1-12"


def test_selection_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="dataset.task_class='gestures'"):
        selection_from_config(_dataset(task_class="gestures"))
    with pytest.raises(ConfigError, match=r"dataset.exclude_subjects names subject\(s\) \[9\]"):
        selection_from_config(_dataset(exclude_subjects=[9]))
    with pytest.raises(ConfigError, match="leaves no subject"):
        selection_from_config(_dataset(subjects=[1], exclude_subjects=[1]))
    with pytest.raises(ConfigError, match="leaves no task"):
        selection_from_config(_dataset(tasks=[1, 2], task_class="tool_mediated"))
    with pytest.raises(ConfigError, match=r"dataset.subjects selects \[5\], which the dataset 'd' does not hold"):
        selection_from_config(_dataset(subjects=5), available_subjects=[1, 2, 3, 4])
