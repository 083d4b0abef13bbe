"""A marker-set file's task map (pipeline.core.markers.markerset): the paper's tasks and a lab's own."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.core.markers.markerset import MARKERSET_DIR, MarkerSet, TrialFile, load_markerset
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import TaskInfo

PHASE_SPACE = MARKERSET_DIR / "phase_space.yaml"


def _with_tasks(tmp_path: Path, tasks: dict) -> Path:
    doc = yaml.safe_load(PHASE_SPACE.read_text())
    doc["tasks"] = tasks
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_lab_task_has_its_own_id_name_and_class(tmp_path: Path) -> None:
    path = _with_tasks(tmp_path, {"09": 9, "12": {"task": 12, "label": "drink"},
                                  "50": {"id": 101, "name": "pour water", "class": "kitchen"},
                                  "51": {"id": 102, "name": "push rim", "class": None},
                                  "52": {"id": 103, "name": "serve", "class": "none"},  # YAML's text none: no class
                                  "53": {"id": 104, "name": "wipe table"},  # no class given: none
                                  "54": {"id": 105, "name": "carry tray", "class": "transitive"}})
    mset = load_markerset(path)
    assert mset.parse_name("S01_T50_R2.c3d") == TrialFile(1, 101, 2)
    table = mset.task_table
    assert table.tasks == (
        TaskInfo(9, "Pointing straight ahead (outstretched arm)", "intransitive"), TaskInfo(12, "drink", "transitive"),
        TaskInfo(101, "pour water", "kitchen"), TaskInfo(102, "push rim", None), TaskInfo(103, "serve", None),
        TaskInfo(104, "wipe table", None), TaskInfo(105, "carry tray", "transitive"))
    assert table.classes == ("intransitive", "transitive", "kitchen")  # Table 5's first, then the lab's
    assert table.ids_of_class("transitive") == [12, 105]  # a lab task may join a paper class
    assert mset.task_label(101) == "pour water" and mset.paper_tasks == [9, 12, 101, 102, 103, 104, 105]
    # The raw manifest's copy reads back to the same set.
    assert MarkerSet.from_dict(mset.to_dict(), "manifest").task_table == table


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"id": 9, "name": "reach"}, r"tasks.50.id: 9 is the paper's task 9 \(Pointing straight ahead .*\): write "
                                     r"\{task: 9\} to mean that task, or give the lab's own task an id 31-127"),
        ({"id": 128, "name": "reach"}, r"tasks.50.id: must be an integer 1-127"),
        ({"id": True, "name": "reach"}, r"tasks.50.id: must be an integer 1-127"),
        ({"id": 101}, r"tasks.50: missing key\(s\) \['name'\]"),
        ({"id": 101, "name": "  "}, r"tasks.50.name: must be the task's name"),
        ({"id": 101, "name": "reach", "class": "sport ball"}, r"tasks.50.class: must be a class name"),
        ({"id": 101, "name": "reach", "label": "x"}, r"tasks.50: unknown key\(s\) \['label'\]"),
        ({"task": 101}, r"tasks.50: the paper task must be an id 1-30 \(Table 5\), got 101 \(a lab's own task is "
                        r"\{id: n, name: text, class: c\}"),
        ({"task": 9, "class": "sport"}, r"tasks.50: unknown key\(s\) \['class'\]"),  # a paper task keeps its class
        ({"id": 9.5, "name": "reach"}, r"tasks.50.id: must be an integer"),
    ],
)
def test_a_bad_task_entry_names_the_key(tmp_path: Path, entry: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=rf"lab.yaml: {message}"):
        load_markerset(_with_tasks(tmp_path, {"09": 9, "50": entry}))


def test_one_id_for_two_labels_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"tasks: task id\(s\) \[101\] mapped from more than one recorded label"):
        load_markerset(_with_tasks(tmp_path, {"50": {"id": 101, "name": "a"}, "51": {"id": 101, "name": "b"}}))
