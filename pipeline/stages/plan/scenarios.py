"""Planning scenarios: the paper's Tables 1-2 as data, selection and obstacle placement.

A scenario is a task (T1..T4: start and goal poses, Table 1), an obstacle
count (0, 1, 2: Table 2) and a placement of the obstacles (the valid values,
and which of them ``plan.*`` selects, are in :mod:`pipeline.config.plan`):

* ``paper``: Table 2's centres as given, in the chest-plate frame. The
  paper's kinematics (its shoulder offset) are unpublished, so these spheres
  need not touch this project's free-motion paths (ARM_MODEL.md).
* ``on_free_path``: the paper's protocol ("we decided to place the obstacles
  along the optimal trajectories computed for the free-motion case"): same
  radii, each centre moved to the point of this project's free-motion arm
  path (the three segments swept over the motion) nearest to the Table 2
  centre, so the free motion goes right through it. Only *admissible* points
  are used: a sphere there must not contain the arm at the start or goal pose
  nor the shoulder (fixed, so never avoidable), with ``margin_mm`` to spare;
  otherwise no planner could clear it. A second sphere must not overlap the
  first (else both Table 2 centres of a task may land on the same point).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.config.yaml_text import parse_yaml
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class ScenarioData:
    """The contents of ``plan.scenarios_file``.

    Attributes
    ----------
    poses : dict
        task -> (q0 (7,), q_fin (7,)) in rad.
    obstacles : dict
        task -> {n: array (n, 4) of [x, y, z, radius] mm}.
    texts : dict
        task -> description.
    paper : dict
        The paper's results (Tables 3 and 4) for the report.
    """

    poses: dict[str, tuple[FloatArray, FloatArray]]
    obstacles: dict[str, dict[int, FloatArray]]
    texts: dict[str, str]
    paper: dict[str, Any]


def load_scenarios(path: str | Path) -> ScenarioData:
    """Read and check the scenario YAML (tasks, obstacles, paper), naming the file and key at fault."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"plan.scenarios_file: {path} does not exist")
    try:
        raw = parse_yaml(path.read_text())
    except yaml.YAMLError as exc:
        raise DataError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(raw, dict) or "tasks" not in raw or "obstacles" not in raw:
        raise DataError(f"{path}: needs top-level keys 'tasks' and 'obstacles'")
    poses: dict[str, tuple[FloatArray, FloatArray]] = {}
    texts: dict[str, str] = {}
    obstacles: dict[str, dict[int, FloatArray]] = {}
    for task, entry in raw["tasks"].items():
        try:
            q0 = np.asarray(entry["q0"], dtype=float)
            qf = np.asarray(entry["q_fin"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{path}: tasks.{task} needs q0 and q_fin lists of 7 angles (rad): {exc}") from exc
        if q0.shape != (N_JOINTS,) or qf.shape != (N_JOINTS,):
            raise DataError(f"{path}: tasks.{task}.q0/q_fin must hold 7 angles, got {q0.size} and {qf.size}")
        poses[str(task)] = (q0, qf)
        texts[str(task)] = str(entry.get("text", ""))
    for task, sets in raw["obstacles"].items():
        obstacles[str(task)] = {}
        for n, spheres in sets.items():
            arr = np.asarray(spheres, dtype=float).reshape(-1, 4) if spheres else np.zeros((0, 4))
            if arr.shape[0] != int(n):
                raise DataError(f"{path}: obstacles.{task}.{n} lists {arr.shape[0]} spheres, expected {n}")
            if np.any(arr[:, 3] <= 0):
                raise DataError(f"{path}: obstacles.{task}.{n} has a non-positive radius")
            obstacles[str(task)][int(n)] = arr
    return ScenarioData(poses=poses, obstacles=obstacles, texts=texts, paper=raw.get("paper", {}) or {})


def swept_points(points_mm: FloatArray, per_segment: int = 16) -> FloatArray:
    """Points along the three segments of every sample: shape (m * 3 * per_segment, 3)."""
    s = np.linspace(0.0, 1.0, per_segment)
    a, b = points_mm[:, :3], points_mm[:, 1:]
    return (a[:, :, None, :] * (1 - s)[None, None, :, None] + b[:, :, None, :] * s[None, None, :, None]).reshape(-1, 3)


def place_on_free_path(
    centre_mm: FloatArray,
    radius_mm: float,
    path_points_mm: FloatArray,
    start_points_mm: FloatArray,
    goal_points_mm: FloatArray,
    *,
    margin_mm: float = 10.0,
    placed: FloatArray | None = None,
) -> FloatArray:
    """The admissible point of the free-motion arm path nearest to ``centre_mm``.

    Parameters
    ----------
    centre_mm : array, shape (3,)
        Table 2 centre.
    radius_mm : float
    path_points_mm : array, shape (m, 4, 3)
        Arm points (shoulder..hand) along the free motion.
    start_points_mm, goal_points_mm : array, shape (4, 3)
        Arm at the start and goal poses.
    margin_mm : float
        A sphere at the chosen point keeps this much clear of the start and
        goal arm and of the shoulder.
    placed : array, shape (k, 4), optional
        Spheres already placed in this scenario: the new one must not overlap
        them (two Table 2 centres near each other would otherwise land on the
        same path point and make one sphere of two).

    Returns
    -------
    centre : array, shape (3,)

    Raises
    ------
    DataError
        If no point of the path is admissible.
    """
    from pipeline.stages.plan.obstacles import segment_distances

    cand = swept_points(path_points_mm)
    need = radius_mm + margin_mm
    d_start = segment_distances(start_points_mm[None], cand).distance_mm.reshape(cand.shape[0], -1).min(axis=1)
    d_goal = segment_distances(goal_points_mm[None], cand).distance_mm.reshape(cand.shape[0], -1).min(axis=1)
    d_sh = np.linalg.norm(cand - start_points_mm[0], axis=1)
    ok = (d_start > need) & (d_goal > need) & (d_sh > need)
    if placed is not None:
        for other in np.asarray(placed, dtype=float).reshape(-1, 4):
            ok &= np.linalg.norm(cand - other[:3], axis=1) >= other[3] + radius_mm
    if not ok.any():
        raise DataError(f"no point of the free-motion path can hold a sphere of radius {radius_mm:g} mm "
                        "clear of the start and goal poses")
    cand = cand[ok]
    return cand[np.argmin(np.linalg.norm(cand - centre_mm, axis=1))]
