"""Selections and their tags (pipeline.core.runs.context)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.core.runs.context import selection_from_config, subject_ids, task_ids
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import tasks_of_class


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


def test_task_ids_are_the_papers() -> None:
    assert task_ids([3, 1]) == [1, 3]
    with pytest.raises(ConfigError, match=r"unknown task id\(s\) \[0, 31\]"):
        task_ids([0, 1, 31])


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
