"""Which dataset the pipeline works on, and which part of it a stage selects."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional


@dataclass
class DatasetConfig:
    """Dataset identity (generation) and analysis selection.

    ``name``, ``source``, ``subjects``, ``tasks``, ``reps`` and ``seed`` define
    what the synth stage generates (or which recorded trials are imported).
    Later stages process the trials of that dataset that match the selection:
    ``subjects``, ``tasks``, ``task_class`` and ``exclude_subjects``.
    """

    name: str = "synthetic"  # folder under data/raw and data/processed
    source: str = "synthetic"  # synthetic | ue_adl (recorded Vicon data in shared/data/ue_adl)
    subjects: Any = 33  # a count (ids 1..n) or a list of subject ids
    tasks: list[int] = field(default_factory=lambda: list(range(1, 31)))  # task ids 1-30 (paper Table 5)
    reps: int = 3  # repetitions of each task per subject
    seed: int = 0  # seed of the synthetic generator: same seed, byte-identical files
    task_class: Optional[str] = None  # selection: intransitive | transitive | tool_mediated
    exclude_subjects: list[int] = field(default_factory=list)  # selection: e.g. leave-one-subject-out
    overwrite: bool = False  # replace an existing dataset of the same name but other settings
    recorded_dir: Optional[str] = None  # source=ue_adl: folder of the recordings (default <paths.shared>/data/ue_adl)
