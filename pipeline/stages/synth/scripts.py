"""Task scripts: the phases of each daily-living task, as data from ``conf/synth/``.

A script is a list of phases between named key poses (joint space, rad). Loading
validates everything (unknown poses, joints, kinds, durations) so a bad script
fails at start-up with the task and phase named.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from pipeline.config.yaml_text import parse_yaml
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.types import FloatArray

MOVE_KINDS = ("reach", "transport", "return")
STILL_KINDS = ("grasp", "hold")
OSCILLATE_KINDS = ("manipulate",)
REST_POSE = "rest"


@dataclass(frozen=True)
class Phase:
    """One phase of a task script.

    Attributes
    ----------
    kind : str
        reach / transport / return (move), grasp / hold (still), manipulate (oscillate).
    duration_s : float
        Nominal duration.
    to : str or None
        Target key pose of a move.
    offset_rad : array, shape (7,)
        Per-joint offset added to the target pose (moves).
    joints : tuple of int
        0-based joints a manipulation oscillates.
    amplitude_rad : tuple of float
        Oscillation amplitude of each of ``joints``.
    cycles : int
        Number of oscillations.
    """

    kind: str
    duration_s: float
    to: str | None = None
    offset_rad: FloatArray = field(default_factory=lambda: np.zeros(N_JOINTS))
    joints: tuple[int, ...] = ()
    amplitude_rad: tuple[float, ...] = ()
    cycles: int = 0

    @property
    def is_move(self) -> bool:
        return self.kind in MOVE_KINDS


@dataclass(frozen=True)
class TaskLibrary:
    """Key poses and task scripts."""

    key_poses: dict[str, FloatArray]
    scripts: dict[int, tuple[Phase, ...]]


def _joint_index(name: str, where: str) -> int:
    if name not in JOINT_COLUMNS:
        raise ConfigError(f"{where}: unknown joint {name!r}; joints are {', '.join(JOINT_COLUMNS)}")
    return JOINT_COLUMNS.index(name)


def _read_yaml(path: Path) -> dict:
    if not path.exists():
        raise ConfigError(f"synth script file {path} does not exist")
    try:
        data = parse_yaml(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def _parse_phase(raw: dict, where: str, poses: dict[str, FloatArray]) -> Phase:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: a phase must be a mapping, got {raw!r}")
    allowed = {"kind", "duration_s", "to", "offset", "joints", "amplitude_rad", "cycles"}
    extra = set(raw) - allowed
    if extra:
        raise ConfigError(f"{where}: unknown key(s) {sorted(extra)}; allowed {sorted(allowed)}")
    kind = raw.get("kind")
    if kind not in MOVE_KINDS + STILL_KINDS + OSCILLATE_KINDS:
        raise ConfigError(f"{where}: unknown phase kind {kind!r}")
    duration = raw.get("duration_s")
    if not isinstance(duration, (int, float)) or duration <= 0:
        raise ConfigError(f"{where}: duration_s must be a positive number, got {duration!r}")
    if kind in MOVE_KINDS:
        to = raw.get("to")
        if to not in poses:
            raise ConfigError(f"{where}: unknown key pose {to!r}; known poses: {', '.join(sorted(poses))}")
        offset = np.zeros(N_JOINTS)
        for name, value in (raw.get("offset") or {}).items():
            offset[_joint_index(name, where)] = float(value)
        return Phase(kind=kind, duration_s=float(duration), to=to, offset_rad=offset)
    if kind in OSCILLATE_KINDS:
        joints = tuple(_joint_index(j, where) for j in raw.get("joints") or [])
        amps = tuple(float(a) for a in raw.get("amplitude_rad") or [])
        cycles = raw.get("cycles")
        if not joints or len(joints) != len(amps):
            raise ConfigError(f"{where}: manipulate needs `joints` and one `amplitude_rad` per joint")
        if not isinstance(cycles, int) or cycles < 1:
            raise ConfigError(f"{where}: cycles must be a positive integer, got {cycles!r}")
        return Phase(kind=kind, duration_s=float(duration), joints=joints, amplitude_rad=amps, cycles=cycles)
    return Phase(kind=kind, duration_s=float(duration))


def load_task_library(scripts_file: Path, key_poses_file: Path, joint_limits_rad: FloatArray) -> TaskLibrary:
    """Load and validate key poses and task scripts.

    Parameters
    ----------
    scripts_file, key_poses_file : Path
        YAML files (see ``conf/synth/``).
    joint_limits_rad : array, shape (7, 2)
        Every key pose must lie inside these ranges.
    """
    raw_poses = _read_yaml(key_poses_file).get("key_poses")
    if not isinstance(raw_poses, dict) or REST_POSE not in raw_poses:
        raise ConfigError(f"{key_poses_file}: needs a `key_poses` mapping that includes `{REST_POSE}`")
    poses: dict[str, FloatArray] = {}
    for name, values in raw_poses.items():
        q = np.asarray(values, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ConfigError(f"{key_poses_file}: key pose {name!r} needs 7 joint angles, got {values!r}")
        outside = [JOINT_COLUMNS[j] for j in range(N_JOINTS)
                   if not joint_limits_rad[j, 0] <= q[j] <= joint_limits_rad[j, 1]]
        if outside:
            raise ConfigError(f"{key_poses_file}: key pose {name!r} is outside the joint ranges in {outside}")
        poses[str(name)] = q
    raw_tasks = _read_yaml(scripts_file).get("tasks")
    if not isinstance(raw_tasks, dict):
        raise ConfigError(f"{scripts_file}: needs a `tasks` mapping of task id -> phases")
    scripts: dict[int, tuple[Phase, ...]] = {}
    for task, phases in raw_tasks.items():
        where = f"{scripts_file} task {task}"
        if not isinstance(phases, list) or not phases:
            raise ConfigError(f"{where}: needs a non-empty list of phases")
        parsed = tuple(_parse_phase(p, f"{where} phase {i + 1}", poses) for i, p in enumerate(phases))
        if not parsed[-1].is_move or parsed[-1].to != REST_POSE:
            raise ConfigError(f"{where}: the last phase must return to `{REST_POSE}`")
        scripts[int(task)] = parsed
    return TaskLibrary(key_poses=poses, scripts=scripts)
