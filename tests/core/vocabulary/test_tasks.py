"""Table 5 and a dataset's task table (pipeline.core.vocabulary.tasks)."""

from __future__ import annotations

import pytest

from pipeline.core.vocabulary.tasks import PAPER_TASKS, TASK_CLASSES, TASKS, TaskInfo, TaskTable, tasks_of_class


def test_the_paper_table_is_table_5() -> None:
    assert PAPER_TASKS.ids == list(range(1, 31)) and PAPER_TASKS.classes == TASK_CLASSES
    for c in TASK_CLASSES:
        assert PAPER_TASKS.ids_of_class(c) == tasks_of_class(c)
    assert PAPER_TASKS[12] == TaskInfo(12, TASKS[12][1], "transitive") and PAPER_TASKS[12].paper


def test_a_lab_table_keeps_its_names_classes_and_classless_tasks() -> None:
    table = TaskTable((TaskInfo(101, "pour water", "kitchen"), TaskInfo(9, "reach", "intransitive"),
                       TaskInfo(102, "push rim", None), TaskInfo(103, "serve", "sport")))
    assert table.classes == ("intransitive", "kitchen", "sport")  # Table 5's first, then the lab's, sorted
    assert table.class_of(102) is None and table[102].class_label == "no class" and not table[102].paper
    assert table[101].label() == "task 101 (pour water, kitchen)"
    assert table.get(5) is None and 5 not in table and 103 in table
    assert table.restricted([9, 102]).ids == [9, 102]
    assert TaskTable.from_records(table.to_records()) == table
    with pytest.raises(ValueError, match=r"unknown task class 'none'; the dataset's classes are intransitive, kitchen"):
        table.ids_of_class("none")  # a task of no class is never a class's
    with pytest.raises(KeyError, match=r"task 5 is not in the dataset's task table"):
        table[5]


def test_a_table_refuses_a_repeated_or_out_of_range_id() -> None:
    with pytest.raises(ValueError, match="lists an id twice"):
        TaskTable((TaskInfo(101, "a", None), TaskInfo(101, "b", None)))
    with pytest.raises(ValueError, match=r"task id\(s\) \[0, 128\] outside 1-127"):
        TaskTable((TaskInfo(0, "static", None), TaskInfo(128, "b", None)))
