"""The paper's 30 daily-living tasks (its Table 5) and their classes."""

from __future__ import annotations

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


def task_class(task_id: int) -> str:
    """Class of a task id (1-30)."""
    return TASKS[task_id][0]


def tasks_of_class(name: str) -> list[int]:
    """Task ids of one class, in order."""
    if name not in TASK_CLASSES:
        raise ValueError(f"unknown task class {name!r}; expected one of {TASK_CLASSES}")
    return [t for t, (c, _) in TASKS.items() if c == name]
