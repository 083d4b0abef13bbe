"""Which dataset the pipeline works on, and which part of it a stage selects."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from pipeline.config.checks import require
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import CLASS_NAME, TASK_CLASSES, TASKS


class Source(StrEnum):
    """Where the synth stage's dataset comes from."""

    synthetic = "synthetic"  # generated (the embedded default)
    recorded = "recorded"  # imported from the recordings in dataset.recorded_dir, read through dataset.markerset


@dataclass
class PostureConfig:
    """The import's checks of each subject's still posture (``dataset.source=recorded``).

    The posture is the subject's static trial or, where the marker-set file
    has no ``files.static``, the stillest window of its trials
    (:func:`pipeline.core.markers.lab_axes.stillest_window`), which then
    gives a cluster model its layouts and landmarks.
    """

    # the trunk's long axis (a plate's z, or sternum -> acromions' midpoint) may lean this far from the
    # marker set's lab.up before the import stops (a wrong up axis is 90 or 180 deg off)
    max_tilt_deg: float = 45.0
    window_s: float = 1.0  # length of the stillest window, where there is no static trial
    # a window whose fastest marker moves faster than this (mm/s, over 0.1 s) is not still enough
    max_speed_mm_s: float = 50.0

    def __post_init__(self) -> None:
        require(0 < self.max_tilt_deg < 90, "dataset.posture.max_tilt_deg", self.max_tilt_deg,
                "must be in (0, 90) deg (a wrong lab.up is 90 deg off or more)")
        # Marker speeds are measured over 0.1 s (pipeline.core.markers.lab_axes.SPEED_SPAN_S): a window holds two spans.
        require(self.window_s >= 0.2, "dataset.posture.window_s", self.window_s,
                "must be >= 0.2 s (twice the 0.1 s that marker speeds are measured over)")
        require(self.max_speed_mm_s > 0, "dataset.posture.max_speed_mm_s", self.max_speed_mm_s, "must be > 0 (mm/s)")


@dataclass
class DatasetConfig:
    """Dataset identity (generation) and analysis selection.

    ``name``, ``source``, ``subjects``, ``tasks``, ``reps`` and ``seed`` define
    what the synth stage generates (or which recorded trials are imported:
    ``source=recorded`` reads the recordings in ``recorded_dir`` as the
    marker-set file ``markerset`` describes, :mod:`pipeline.core.markers.markerset`).
    Later stages process the trials of that dataset that match the selection:
    ``subjects``, ``tasks``, ``task_class`` and ``exclude_subjects``.

    The synthetic source generates the full grid ``subjects x tasks x reps`` of
    the paper's tasks (Table 5). A recorded dataset imports the trials that
    exist within ``subjects``, ``tasks`` and ``reps`` (filters: a missing
    combination is reported, not an error), or exactly the trials ``trials``
    names (each must exist). ``task_class`` names a class of the dataset's
    tasks: Table 5's, or one the marker-set file's task map gives a lab's own task.
    """

    name: str = "synthetic"  # folder under data/raw (one keyed dataset per settings) and data/processed
    source: Source = Source.synthetic  # synthetic (generated) | recorded (imported from recorded_dir)
    subjects: Any = 33  # a count (ids 1..n) or a list of subject ids
    tasks: list[int] = field(default_factory=lambda: list(range(1, 31)))  # ids: 1-30 Table 5, 31-127 a lab's own
    reps: int = 3  # repetitions of each task per subject
    seed: int = 0  # seed of the synthetic generator: same seed, byte-identical files
    task_class: str | None = None  # selection: intransitive | transitive | tool_mediated, or a class of a lab's tasks
    exclude_subjects: list[int] = field(default_factory=list)  # selection: e.g. leave-one-subject-out
    recorded_dir: str | None = None  # source=recorded: the folder of the recordings (relative: from paths.root)
    markerset: str | None = None  # source=recorded: conf/markerset/<name>.yaml (ue_adl, phase_space) or a .yaml path
    posture: PostureConfig = field(default_factory=PostureConfig)  # source=recorded: lab-axis check, still window
    # source=recorded: import exactly these [subject, task, rep] trials, each of which must exist (empty: every
    # recorded trial within subjects, tasks and reps)
    trials: list[list[int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        # A plain folder name: ".." or "/" would write outside data/raw/ and data/processed/; a hidden name
        # (".x") is what the store uses for its temporaries.
        require(bool(self.name) and not self.name.startswith(".") and "/" not in self.name and "\\" not in self.name,
                "dataset.name", self.name, "must be a plain folder name (not empty, no '/', not starting with '.')")
        require(self.reps >= 1, "dataset.reps", self.reps, "must be >= 1")
        if self.task_class is not None:
            require(bool(CLASS_NAME.fullmatch(self.task_class)), "dataset.task_class", self.task_class,
                    "must be a task class name (letters, digits, '_', '-')")
        if self.source == Source.synthetic:
            # The generator scripts Table 5's tasks; a lab's own task ids and classes exist only in recorded data.
            unknown = sorted({t for t in self.tasks if t not in TASKS})
            if unknown:
                raise ConfigError(f"dataset.tasks has unknown task id(s) {unknown}: the synthetic source generates the "
                                  f"paper's tasks 1-{max(TASKS)} (Table 5)")
            require(self.task_class is None or self.task_class in TASK_CLASSES, "dataset.task_class", self.task_class,
                    f"must be one of {', '.join(TASK_CLASSES)} (the classes of Table 5) or null")
            require(not self.trials, "dataset.trials", self.trials,
                    "selects recorded trials; the synthetic source generates the full subjects x tasks x reps grid")
        for i, trial in enumerate(self.trials):
            require(len(trial) == 3, f"dataset.trials[{i}]", trial, "must be [subject, task, rep]")
        if self.source == Source.recorded:
            require(bool(self.recorded_dir), "dataset.recorded_dir", self.recorded_dir,
                    "must name the folder of the recordings for dataset.source=recorded")
            require(bool(self.markerset), "dataset.markerset", self.markerset,
                    "must name the marker-set file (conf/markerset/<name>.yaml or a path) for dataset.source=recorded")
