"""What a config selects for the dataset, and regenerating trials.

The task scripts, the marker model that generates markers, the folder of the
recordings and their marker set.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from pipeline.config import Config
from pipeline.core.markers.markerset import MarkerSet, load_markerset, markerset_path
from pipeline.core.markers.models import RigidSupportMarkerModel
from pipeline.core.runs.context import task_ids
from pipeline.stages.synth.generate import SyntheticSubject, SyntheticTrial, generate_subject
from pipeline.stages.synth.scripts import TaskLibrary, load_task_library


def _root(cfg: Config) -> Path:
    return Path(cfg.paths.root).expanduser().resolve()


def task_library(cfg: Config) -> TaskLibrary:
    """The key poses and task scripts of ``synth.motion.*``, checked against ``arm.joint_limits_rad``."""
    root = _root(cfg)
    motion = cfg.synth.motion
    return load_task_library(
        root / motion.scripts_file, root / motion.key_poses_file, np.asarray(cfg.arm.joint_limits_rad, dtype=float)
    )


def task_files_sha256(cfg: Config) -> dict[str, str | None]:
    """The SHA-256 of the task-script and key-pose files (``synth.motion.scripts_file``, ``key_poses_file``).

    The dataset's settings hold them: the config holds only the files' paths,
    and the generated motions follow the files' content (None: no such file).
    """
    root, motion = _root(cfg), cfg.synth.motion
    out: dict[str, str | None] = {}
    for key, name in (("scripts_file", motion.scripts_file), ("key_poses_file", motion.key_poses_file)):
        path = root / name
        out[key] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    return out


def recorded_dir(cfg: Config) -> Path:
    """The folder of the recordings, ``dataset.recorded_dir`` (a relative path is from ``paths.root``)."""
    path = Path(str(cfg.dataset.recorded_dir)).expanduser()
    return path if path.is_absolute() else _root(cfg) / path


def markerset(cfg: Config) -> MarkerSet:
    """The marker-set file ``dataset.markerset`` names, validated (ConfigError naming the file and the key)."""
    return load_markerset(markerset_path(str(cfg.dataset.markerset), _root(cfg)))


def marker_model(cfg: Config) -> RigidSupportMarkerModel:
    """The Phase-Space rigid-support marker model used to generate markers."""
    return RigidSupportMarkerModel(hand_length_mm=float(cfg.arm.hand_length_mm))


def _generate(cfg: Config, subject: int, library: TaskLibrary, model: RigidSupportMarkerModel) -> SyntheticSubject:
    return generate_subject(
        subject, task_ids(cfg.dataset.tasks), int(cfg.dataset.reps), int(cfg.dataset.seed), library,
        cfg.synth, model, np.asarray(cfg.arm.joint_limits_rad, dtype=float),
    )


def generate_trials(cfg: Config, subject: int, pairs: list[tuple[int, int]], library: TaskLibrary,
                     model: RigidSupportMarkerModel) -> list[SyntheticTrial]:
    """Regenerate only some trials of a subject (deterministic: same bytes as the full run).

    ``pairs`` are the ``(task, rep)`` of the trials wanted.
    """
    full = generate_subject(
        subject, sorted({t for t, _ in pairs}), max(r for _, r in pairs), int(cfg.dataset.seed), library,
        cfg.synth, model, np.asarray(cfg.arm.joint_limits_rad, dtype=float),
    )
    wanted = set(pairs)
    return [t for t in full.trials if (t.task, t.rep) in wanted]


