"""The raw dataset's task table (pipeline.core.artifacts.tasks): stored, read back, or Table 5."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.config import compose_config, resolve_config
from pipeline.core.artifacts.raw import FORMAT
from pipeline.core.artifacts.tasks import (
    TASK_TABLE,
    configured_task_table,
    dataset_task_table,
    manifest_task_table,
    read_task_table,
)
from pipeline.core.io.files import write_json
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskInfo


def test_a_stored_table_is_read_back(tmp_path: Path) -> None:
    records = [{"task": 9, "name": "reach", "class": "intransitive"}, {"task": 101, "name": "pour", "class": None}]
    write_json({"format": FORMAT, TASK_TABLE: records}, tmp_path / "manifest.json")
    assert read_task_table(tmp_path).tasks == (TaskInfo(9, "reach", "intransitive"), TaskInfo(101, "pour", None))
    assert dataset_task_table(tmp_path / "absent") == PAPER_TASKS  # no dataset there: Table 5


def test_a_manifest_without_a_table_is_table_5_named_by_its_labels() -> None:
    assert manifest_task_table({"format": FORMAT}) == PAPER_TASKS  # a synthetic dataset
    table = manifest_task_table({"format": FORMAT, "task_labels": {"12": "drinking (UE-ADL D)"}})
    assert table[12] == TaskInfo(12, "drinking (UE-ADL D)", "transitive") and table[9] == PAPER_TASKS[9]


def test_a_malformed_table_names_the_manifest() -> None:
    with pytest.raises(DataError, match=r"m.json: malformed task_table"):
        manifest_task_table({TASK_TABLE: [{"task": 101, "name": "pour"}]}, "m.json")  # no class key


def test_the_configured_table_is_the_marker_sets_or_table_5() -> None:
    assert configured_task_table(resolve_config(compose_config([]))) == PAPER_TASKS
    ue_adl = configured_task_table(resolve_config(compose_config(["dataset=ue_adl"])))
    assert ue_adl.ids == [9, 12, 17, 18] and ue_adl[12] == TaskInfo(12, "drinking (UE-ADL D)", "transitive")
