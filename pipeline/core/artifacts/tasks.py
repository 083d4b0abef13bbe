"""The raw dataset's task table: the id, name and class of every task it holds.

A recorded dataset's manifest stores the table (key :data:`TASK_TABLE`, one
``{task, name, class}`` record per selected task, from the marker-set file's
task map), so the stages after synth group by the lab's own tasks and classes
from the dataset alone, never from the marker-set file. A synthetic dataset
holds the paper's tasks and stores no table: its table is Table 5
(:data:`~pipeline.core.vocabulary.tasks.PAPER_TASKS`), as is that of a dataset
written before tables were stored.

Before the dataset exists (stage keys and start-up checks), :func:`configured_task_table`
gives the table the synth stage will write for a config.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.config import Config
from pipeline.config.dataset import Source
from pipeline.core.artifacts.raw import MANIFEST, read_manifest
from pipeline.core.markers.markerset import load_markerset, markerset_path
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskInfo, TaskTable

#: The manifest's key of the task table.
TASK_TABLE = "task_table"


def manifest_task_table(manifest: dict[str, Any], source: str = MANIFEST) -> TaskTable:
    """The task table of a raw manifest: its :data:`TASK_TABLE`, else Table 5 (named by ``task_labels`` if any).

    Raises
    ------
    DataError
        Naming ``source`` when the stored table is malformed.
    """
    records = manifest.get(TASK_TABLE)
    if records is None:
        labels = {int(k): str(v) for k, v in (manifest.get("task_labels") or {}).items()}
        return TaskTable(tuple(TaskInfo(t.id, labels.get(t.id, t.name), t.task_class) for t in PAPER_TASKS.tasks))
    try:
        return TaskTable.from_records(records)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{source}: malformed {TASK_TABLE} ({exc!r}); rerun +stage=synth with cache.force=[synth]"
                        ) from exc


def read_task_table(raw_dir: Path) -> TaskTable:
    """The task table of the raw dataset in ``raw_dir`` (:func:`manifest_task_table` of its manifest)."""
    return manifest_task_table(read_manifest(raw_dir), str(raw_dir / MANIFEST))


def configured_task_table(cfg: Config) -> TaskTable:
    """The task table the synth stage writes for ``cfg``: Table 5, or the marker-set file's tasks (recorded data).

    For stage keys and start-up checks, before the dataset exists; a stage
    that reads the dataset takes its table from the manifest (:func:`read_task_table`).
    """
    if cfg.dataset.source != Source.recorded:
        return PAPER_TASKS
    root = Path(cfg.paths.root).expanduser().resolve()
    return load_markerset(markerset_path(str(cfg.dataset.markerset), root)).task_table


def dataset_task_table(raw_dir: Path) -> TaskTable:
    """The task table of the dataset in ``raw_dir``; Table 5 where it has no manifest (curves or joints written
    without a raw dataset, whose selection is checked against the trials they hold)."""
    return read_task_table(raw_dir) if (raw_dir / MANIFEST).exists() else PAPER_TASKS
