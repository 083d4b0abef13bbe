"""Which dataset the pipeline works on, and which part of it a stage selects."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Optional

from pipeline.config.checks import require
from pipeline.core.tasks import TASK_CLASSES


class Source(StrEnum):
    """Where the synth stage's dataset comes from."""

    synthetic = "synthetic"  # generated (the embedded default)
    ue_adl = "ue_adl"  # recorded UE-ADL Vicon trials (shared/data/ue_adl)


#: The paper's task classes (Table 5), as a choice.
TaskClass = StrEnum("TaskClass", {name: name for name in TASK_CLASSES})


@dataclass
class DatasetConfig:
    """Dataset identity (generation) and analysis selection.

    ``name``, ``source``, ``subjects``, ``tasks``, ``reps`` and ``seed`` define
    what the synth stage generates (or which recorded trials are imported).
    Later stages process the trials of that dataset that match the selection:
    ``subjects``, ``tasks``, ``task_class`` and ``exclude_subjects``.
    """

    name: str = "synthetic"  # folder under data/raw and data/processed
    source: Source = Source.synthetic  # synthetic | ue_adl (recorded Vicon data in shared/data/ue_adl)
    subjects: Any = 33  # a count (ids 1..n) or a list of subject ids
    tasks: list[int] = field(default_factory=lambda: list(range(1, 31)))  # task ids 1-30 (paper Table 5)
    reps: int = 3  # repetitions of each task per subject
    seed: int = 0  # seed of the synthetic generator: same seed, byte-identical files
    task_class: Optional[TaskClass] = None  # selection: intransitive | transitive | tool_mediated
    exclude_subjects: list[int] = field(default_factory=list)  # selection: e.g. leave-one-subject-out
    overwrite: bool = False  # replace an existing dataset of the same name but other settings
    recorded_dir: Optional[str] = None  # source=ue_adl: folder of the recordings (default <paths.shared>/data/ue_adl)

    def __post_init__(self) -> None:
        require(bool(self.name) and "/" not in self.name, "dataset.name", self.name, "must be a non-empty folder name")
        require(self.reps >= 1, "dataset.reps", self.reps, "must be >= 1")
