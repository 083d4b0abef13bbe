"""The paper's 30 daily-living tasks (its Table 5) and their classes, and a dataset's task table.

A recorded dataset may hold tasks that are not in Table 5 (a lab's own, named in its
marker-set file): :class:`TaskTable` is the table of the tasks a dataset holds, which every
stage that groups by task or class reads (the raw manifest's ``task_table``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

TASK_CLASSES = ("intransitive", "transitive", "tool_mediated")

#: Task id -> (class, short description), paper Table 5.
TASKS: dict[int, tuple[str, str]] = {
    1: ("intransitive", "Ok gesture (lifting hand from the table)"),
    2: ("intransitive", "Thumb down (lifting hand from the table)"),
    3: ("intransitive", "Exultation (arm up in the air, closed fist)"),
    4: ("intransitive", "Hitchhiking (arm lateral in the frontal plane, elbow extended)"),
    5: ("intransitive", "Block out sun from own face (palm covering the eyes)"),
    6: ("intransitive", "Greet with open hand, moving the wrist (3 times)"),
    7: ("intransitive", "Military salute (lifted elbow)"),
    8: ("intransitive", "Stop gesture (arm along the sagittal plane, open palm)"),
    9: ("intransitive", "Pointing straight ahead (outstretched arm)"),
    10: ("intransitive", "Silence gesture (index finger on the lips)"),
    11: ("transitive", "Grasp a small suitcase, lift it and place it on the floor"),
    12: ("transitive", "Grasp a glass, drink for 3 s, put it back"),
    13: ("transitive", "Grasp a phone receiver, carry it to the ear for 3 s, put it back"),
    14: ("transitive", "Grasp a book from an overhead shelf, put it on the table and open it"),
    15: ("transitive", "Grasp a small cup by the handle, drink for 3 s, put it back"),
    16: ("transitive", "Grasp an apple, mimic biting, put it back"),
    17: ("transitive", "Grasp a hat from its top and place it on own head"),
    18: ("transitive", "Grasp a cup from its top, lift it and put it on the left of the table"),
    19: ("transitive", "Receive a tray (straight ahead) and put it in the middle of the table"),
    20: ("transitive", "Grasp a key in a lock, extract it and put it on the left of the table"),
    21: ("tool_mediated", "Grasp a bottle, pour water into a glass, put the bottle back"),
    22: ("tool_mediated", "Grasp a tennis racket and play a forehand (seated)"),
    23: ("tool_mediated", "Grasp a toothbrush, brush teeth, put it in a holder on the right"),
    24: ("tool_mediated", "Grasp a laptop lid and open it"),
    25: ("tool_mediated", "Grasp a pen on the right and draw a vertical line on the table"),
    26: ("tool_mediated", "Grasp a pencil and put it in a pencil holder on the left"),
    27: ("tool_mediated", "Grasp a tea bag in a cup, remove it and place it on the right"),
    28: ("tool_mediated", "Grasp a doorknob, turn it both ways and open the door"),
    29: ("tool_mediated", "Grasp a tennis ball and place it in a basket on the floor (right)"),
    30: ("tool_mediated", "Grasp a bottle cap, unscrew it and place it overhead on a shelf"),
}


def tasks_of_class(name: str) -> list[int]:
    """Task ids of one class, in order."""
    if name not in TASK_CLASSES:
        raise ValueError(f"unknown task class {name!r}; expected one of {TASK_CLASSES}")
    return [t for t, (c, _) in TASKS.items() if c == name]


#: The range of a task id: the trial key's int8 column, 0 being a recorded dataset's static trial.
TASK_ID_RANGE = (1, 127)

#: What a dataset's task table may name a class (a ``dataset.task_class`` value and a folder tag ``class-<name>``).
CLASS_NAME = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class TaskInfo:
    """One task of a dataset: its id, a name, and its class (None: a task of no class, grouped alone).

    Attributes
    ----------
    id : int
        The trial key's task id: 1-30 a task of the paper's Table 5, any other id in
        :data:`TASK_ID_RANGE` a lab's own task.
    name : str
        How reports name it (Table 5's description, or the lab's text).
    task_class : str or None
        Table 5's class of a paper task; the lab's class, or None, for its own.
    """

    id: int
    name: str
    task_class: str | None

    @property
    def paper(self) -> bool:
        """Whether the task is one of Table 5's (its id is a Table 5 id)."""
        return self.id in TASKS

    @property
    def class_label(self) -> str:
        """The class as reports print it: its name, or ``no class``."""
        return self.task_class if self.task_class is not None else "no class"

    def label(self) -> str:
        """``task 101 (pour water, transitive)`` for reports and messages."""
        return f"task {self.id} ({self.name}, {self.class_label})"


@dataclass(frozen=True)
class TaskTable:
    """The tasks a dataset holds, by id: Table 5's (:meth:`paper`) or a lab's own (the marker-set file's task map).

    Every stage that groups by task or class asks the dataset's table, never
    Table 5 directly, so a lab's own task keeps its name and class. A task of
    no class (``task_class`` None) is grouped alone: :meth:`ids_of_class` never
    returns it and no class-wide group pools it with other tasks.
    """

    tasks: tuple[TaskInfo, ...]

    def __post_init__(self) -> None:
        ids = [t.id for t in self.tasks]
        if len(set(ids)) != len(ids):
            raise ValueError(f"task table lists an id twice: {sorted(ids)}")
        low, high = TASK_ID_RANGE
        bad = [i for i in ids if not low <= i <= high]
        if bad:
            raise ValueError(f"task id(s) {bad} outside {low}-{high}")

    @classmethod
    def paper(cls) -> TaskTable:
        """Table 5: the paper's 30 tasks and their classes."""
        return cls(tuple(TaskInfo(t, text, c) for t, (c, text) in TASKS.items()))

    @property
    def ids(self) -> list[int]:
        """The task ids, in the table's order."""
        return [t.id for t in self.tasks]

    def __contains__(self, task: object) -> bool:
        return any(t.id == task for t in self.tasks)

    def __getitem__(self, task: int) -> TaskInfo:
        info = self.get(task)
        if info is None:
            raise KeyError(f"task {task} is not in the dataset's task table (tasks {self.ids})")
        return info

    def get(self, task: int) -> TaskInfo | None:
        """The task of an id, or None where the table has no such task."""
        return next((t for t in self.tasks if t.id == task), None)

    def class_of(self, task: int) -> str | None:
        """The class of a task id (None: it has none)."""
        return self[task].task_class

    @property
    def classes(self) -> tuple[str, ...]:
        """Every class a task of the table has: Table 5's in their order, then the lab's, sorted."""
        named = {t.task_class for t in self.tasks if t.task_class is not None}
        return tuple(c for c in TASK_CLASSES if c in named) + tuple(sorted(named - set(TASK_CLASSES)))

    def ids_of_class(self, name: str) -> list[int]:
        """Task ids of one class, in the table's order (ValueError naming the classes there are)."""
        if name not in self.classes:
            raise ValueError(f"unknown task class {name!r}; the dataset's classes are {', '.join(self.classes)}")
        return [t.id for t in self.tasks if t.task_class == name]

    def restricted(self, ids: Iterable[int]) -> TaskTable:
        """The table of some of its tasks (those of ``ids``, in the table's order)."""
        keep = set(ids)
        return TaskTable(tuple(t for t in self.tasks if t.id in keep))

    def to_records(self) -> list[dict[str, Any]]:
        """The table as plain data (the raw manifest's ``task_table``): ``{task, name, class}`` per task."""
        return [{"task": t.id, "name": t.name, "class": t.task_class} for t in self.tasks]

    @classmethod
    def from_records(cls, records: Iterable[dict[str, Any]]) -> TaskTable:
        """Read :meth:`to_records` back (KeyError / ValueError on a malformed record)."""
        return cls(tuple(TaskInfo(int(r["task"]), str(r["name"]), None if r["class"] is None else str(r["class"]))
                         for r in records))


#: Table 5 as a :class:`TaskTable`: the task table of a synthetic dataset and of one that stores none.
PAPER_TASKS = TaskTable.paper()
