"""Run context and trial selection shared by every stage."""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pipeline.core.artifacts.raw import MANIFEST, PRODUCER, read_manifest
from pipeline.core.artifacts.tasks import manifest_task_table
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TASK_ID_RANGE, TaskTable

#: Sub-folder of a stage output holding what goes into the run's folder (recordings, figures, summaries).
RUN_FILES = "run"


@dataclass(frozen=True)
class RunContext:
    """Where a stage reads and writes.

    Attributes
    ----------
    run_dir : Path
        This run's folder under ``outputs/`` (logs, ``.rrd`` recordings, figures). While a
        stage computes, the folder it writes those into (copied to the run's folder after).
    dataset_dir : Path
        ``data/raw/<dataset name>``: the raw datasets of this name, one keyed folder per
        synth settings (``<key>/``) and the alias ``latest`` of the newest. The one this
        run reads is :attr:`raw_dir`.
    processed_dir : Path
        ``data/processed/<dataset name>``: every later stage's outputs, each in
        ``<stage>/<key>/`` (:mod:`pipeline.core.runs.store`).
    shared_dir : Path
        Read-only shared material (the paper, recorded data).
    outputs : dict of str to Path
        The output folder of every stage for this run's settings (``<processed>/<stage>/<key>``,
        the raw dataset's ``<dataset_dir>/<key>``), filled by the runner: where a stage reads what
        an earlier one wrote.
    out_dir : Path
        While a stage computes: the (temporary) folder it writes its output into. A property
        reading :attr:`writing_dir`, which raises ``RuntimeError`` in any other context.
    writing_dir : Path or None
        The folder behind :attr:`out_dir`, set by :meth:`writing_to`; None outside a stage's ``run``.
    resume_dir : Path or None
        While a stage computes: where it may keep per-subject results that survive a
        crash, so a rerun with the same settings resumes (removed once the output is whole).
    """

    run_dir: Path
    dataset_dir: Path
    processed_dir: Path
    shared_dir: Path
    outputs: dict[str, Path] = field(default_factory=dict)
    writing_dir: Path | None = None
    resume_dir: Path | None = None

    @classmethod
    def from_config(cls, cfg: Any, run_dir: str | Path) -> RunContext:
        """The folders of a config's ``paths`` and ``dataset.name`` (relative paths from ``paths.root``).

        :attr:`outputs` is empty: the runner fills it in once the stages' keys are known.
        """
        root = Path(cfg.paths.root).expanduser().resolve()

        def under_root(p: str) -> Path:
            path = Path(p).expanduser()
            return path if path.is_absolute() else root / path

        return cls(
            run_dir=Path(run_dir).resolve(),
            dataset_dir=under_root(cfg.paths.raw) / cfg.dataset.name,
            processed_dir=under_root(cfg.paths.processed) / cfg.dataset.name,
            shared_dir=under_root(cfg.paths.shared),
        )

    @property
    def out_dir(self) -> Path:
        """The folder the computing stage writes its output into.

        Raises
        ------
        RuntimeError
            Outside a stage's ``run``: only the context the runner makes with :meth:`writing_to` has one.
        """
        if self.writing_dir is None:
            raise RuntimeError("no output folder in this run context: a stage writes only in run(), into the context "
                               "made by RunContext.writing_to")
        return self.writing_dir

    @property
    def raw_dir(self) -> Path:
        """The raw dataset of this run's settings, ``data/raw/<dataset name>/<key>`` (the output of the stage that
        writes the raw contract, :data:`pipeline.core.artifacts.raw.PRODUCER`)."""
        if PRODUCER not in self.outputs:
            raise KeyError(f"no raw dataset key in this run context (the datasets of {self.dataset_dir} are keyed by "
                           "their settings: fill the context in with pipeline.runner.with_outputs)")
        return self.outputs[PRODUCER]

    def stage_dir(self, stage: str) -> Path:
        """The output folder of ``stage`` for this run's settings (to read what it wrote)."""
        try:
            return self.outputs[stage]
        except KeyError:
            raise KeyError(f"no output folder of stage {stage!r} in this run context") from None

    def writing_to(self, out_dir: Path, resume_dir: Path | None = None) -> RunContext:
        """The context a stage computes in: outputs into ``out_dir``, run files into ``out_dir/run``."""
        return replace(self, writing_dir=out_dir, run_dir=out_dir / RUN_FILES, resume_dir=resume_dir)


def subject_ids(subjects: Any) -> list[int]:
    """Subject ids from ``dataset.subjects``: a count n (ids 1..n) or a list of ids."""
    if isinstance(subjects, bool):
        raise ConfigError(f"dataset.subjects must be a count or a list of ids, got {subjects!r}")
    if isinstance(subjects, int):
        if subjects < 1:
            raise ConfigError(f"dataset.subjects must be at least 1, got {subjects}")
        return list(range(1, subjects + 1))
    try:
        values = list(subjects)
    except TypeError:
        raise ConfigError(f"dataset.subjects must be a count or a list of ids, got {subjects!r}") from None
    # int() would turn 1.5 into subject 1 under a new key: ids must be integers as given.
    not_ids = [s for s in values if isinstance(s, bool) or not isinstance(s, numbers.Integral)]
    if not_ids:
        raise ConfigError(f"dataset.subjects has non-integer id(s) {not_ids}: ids are integers 1, 2, ...")
    ids = [int(s) for s in values]
    if not ids:
        raise ConfigError("dataset.subjects is an empty list: select at least one subject")
    bad = [s for s in ids if s < 1]
    if bad:
        raise ConfigError(f"dataset.subjects has invalid id(s) {bad}: ids start at 1")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"dataset.subjects lists an id twice: {ids}")
    return sorted(ids)


def task_ids(tasks: Any) -> list[int]:
    """Validated task ids from ``dataset.tasks``: integers 1-127 (1-30 the paper's Table 5, others a lab's own).

    Which ids a dataset holds is checked against the dataset itself: the
    synthetic source generates Table 5's (:class:`pipeline.config.dataset.DatasetConfig`),
    a recorded one those of its marker set's task map, later stages those of its manifest.
    """
    values = list(tasks)
    not_ids = [t for t in values if isinstance(t, bool) or not isinstance(t, numbers.Integral)]
    if not_ids:
        raise ConfigError(f"dataset.tasks has non-integer id(s) {not_ids}: task ids are integers")
    ids = [int(t) for t in values]
    if not ids:
        raise ConfigError("dataset.tasks is empty: select at least one task (ids 1-30, or a lab's own)")
    low, high = TASK_ID_RANGE
    unknown = [t for t in ids if not low <= t <= high]
    if unknown:
        raise ConfigError(f"dataset.tasks has unknown task id(s) {unknown}: ids are {low}-{high} (1-30 the paper's "
                          "Table 5, others a lab's own tasks from its marker-set file)")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"dataset.tasks lists a task twice: {ids}")
    return sorted(ids)


@dataclass(frozen=True)
class Selection:
    """The subjects and tasks a stage processes, and a tag naming the subset."""

    subjects: tuple[int, ...]
    tasks: tuple[int, ...]
    tag: str


def _id_list(prefix: str, ids: list[int]) -> str:
    return prefix + "-".join(str(i) for i in ids)


def selection_from_config(
    dataset_cfg: Any,
    available_subjects: list[int] | None = None,
    available_tasks: list[int] | None = None,
    *,
    analysis: bool = True,
    task_table: TaskTable | None = None,
) -> Selection:
    """Resolve ``dataset.subjects/tasks/task_class/exclude_subjects`` into a selection.

    The tag is ``all`` for the whole dataset, otherwise a short description of
    the subset (``class-transitive``, ``excl-s03``, ``tasks-1-2``), so outputs of
    different selections (sweep jobs) never overwrite each other.

    Parameters
    ----------
    dataset_cfg
        The ``dataset`` config node.
    available_subjects, available_tasks : list of int, optional
        What the dataset on disk holds (its manifest). A selection that is a
        strict subset of it gets the subset in its tag; one that asks for ids
        the dataset lacks is an error.
    analysis : bool
        Apply the analysis selection (``task_class``, ``exclude_subjects``), as
        the fpca stage and later do. False: only ``subjects`` and ``tasks``, what
        calibrate, identify and normalize process, so that one identification
        serves every class and leave-one-subject-out job of a sweep.
    task_table : TaskTable, optional
        The dataset's tasks (:mod:`pipeline.core.artifacts.tasks`), whose classes
        ``task_class`` names; Table 5 when not given.
    """
    subjects = subject_ids(dataset_cfg.subjects)
    tasks = task_ids(dataset_cfg.tasks)
    parts = []
    for label, chosen, available in (("subjects", subjects, available_subjects), ("tasks", tasks, available_tasks)):
        if available is None:
            continue
        absent = sorted(set(chosen) - set(available))
        if absent:
            raise ConfigError(
                f"dataset.{label} selects {absent}, which the dataset {dataset_cfg.name!r} does not hold "
                f"(it has {sorted(available)})"
            )
        if set(chosen) != set(available):
            parts.append(_id_list("subj-" if label == "subjects" else "tasks-", chosen))
    if not analysis:
        return Selection(subjects=tuple(subjects), tasks=tuple(tasks), tag="_".join(parts) or "all")
    if dataset_cfg.task_class is not None:
        table = task_table if task_table is not None else PAPER_TASKS
        if dataset_cfg.task_class not in table.classes:
            raise ConfigError(
                f"dataset.task_class={dataset_cfg.task_class!r} is not one of {table.classes} (the classes of the "
                "dataset's tasks; a task of no class is selected by dataset.tasks alone)"
            )
        of_class = table.ids_of_class(dataset_cfg.task_class)
        tasks = [t for t in tasks if t in of_class]
        parts.append(f"class-{dataset_cfg.task_class}")
    excluded = sorted(int(s) for s in dataset_cfg.exclude_subjects)
    if excluded:
        unknown = [s for s in excluded if s not in subjects]
        if unknown:
            raise ConfigError(f"dataset.exclude_subjects names subject(s) {unknown} not in dataset.subjects")
        subjects = [s for s in subjects if s not in excluded]
        parts.append("excl-" + "-".join(f"s{s:02d}" for s in excluded))
    if not subjects:
        raise ConfigError("the selection leaves no subject (dataset.subjects minus dataset.exclude_subjects)")
    if not tasks:
        raise ConfigError("the selection leaves no task (dataset.tasks within dataset.task_class)")
    return Selection(subjects=tuple(subjects), tasks=tuple(tasks), tag="_".join(parts) or "all")


def selection_settings(dataset_cfg: Any, *, analysis: bool = True,
                       task_table: TaskTable | None = None) -> dict[str, list[int]]:
    """The selected subject and task ids, as a stage's key sees them (what the stage processes).

    ``task_table``: the dataset's tasks, whose classes ``dataset.task_class`` names
    (:func:`pipeline.core.artifacts.tasks.configured_task_table`); Table 5 when not given.
    """
    selection = selection_from_config(dataset_cfg, analysis=analysis, task_table=task_table)
    return {"subjects": list(selection.subjects), "tasks": list(selection.tasks)}


def dataset_selection(dataset_cfg: Any, raw_dir: Path, *, analysis: bool = True,
                      keys: Sequence[tuple[int, int, int]] | None = None) -> Selection:
    """The selection checked against what the dataset holds: its manifest, or (without one) the trial ``keys`` given.

    ``raw_dir`` is the run's raw dataset (:attr:`RunContext.raw_dir`, the keyed folder of its settings).
    ``dataset.task_class`` names a class of the manifest's task table (Table 5 without a manifest).
    """
    subjects: list[int] | None
    tasks: list[int] | None
    table = None
    if (raw_dir / MANIFEST).exists():
        manifest = read_manifest(raw_dir)
        subjects, tasks = [int(s) for s in manifest["subjects"]], [int(t) for t in manifest["tasks"]]
        table = manifest_task_table(manifest, str(raw_dir / MANIFEST))
    elif keys is not None:
        subjects, tasks = sorted({k[0] for k in keys}), sorted({k[1] for k in keys})
    else:
        subjects = tasks = None
    return selection_from_config(dataset_cfg, subjects, tasks, analysis=analysis, task_table=table)
