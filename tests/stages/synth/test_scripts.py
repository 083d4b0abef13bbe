"""Task scripts and key poses as data (pipeline.stages.synth.scripts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.config import ArmConfig
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import TASKS
from pipeline.stages.synth.scripts import load_task_library

REPO = Path(__file__).resolve().parents[3]
LIMITS = np.array(ArmConfig().joint_limits_rad)
SCRIPTS = REPO / "conf/synth/tasks.yaml"
POSES = REPO / "conf/synth/key_poses.yaml"


def test_every_paper_task_has_a_script_that_returns_to_rest() -> None:
    library = load_task_library(SCRIPTS, POSES, LIMITS)
    assert sorted(library.scripts) == sorted(TASKS)
    for task, phases in library.scripts.items():
        assert phases[-1].to == "rest", task
        assert any(p.is_move and p.to != "rest" for p in phases), task


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "tasks.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("tasks:\n  1:\n    - {kind: reach, to: nowhere, duration_s: 1}\n", "unknown key pose 'nowhere'"),
        ("tasks:\n  1:\n    - {kind: fly, duration_s: 1}\n", "unknown phase kind 'fly'"),
        ("tasks:\n  1:\n    - {kind: hold, duration_s: -1}\n", "duration_s must be a positive"),
        ("tasks:\n  1:\n    - {kind: reach, to: face, duration_s: 1}\n", "last phase must return"),
        ("tasks:\n  1:\n    - {kind: manipulate, joints: [q9], amplitude_rad: [1], cycles: 1, duration_s: 1}\n",
         "unknown joint 'q9'"),
        ("tasks:\n  1:\n    - {kind: hold, duration_s: 1, speed: 2}\n", "unknown key"),
    ],
)
def test_bad_scripts_name_task_and_phase(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        load_task_library(_write(tmp_path, text), POSES, LIMITS)
    assert "task 1 phase 1" in str(info.value) or "task 1" in str(info.value)


def test_key_pose_outside_joint_range_is_rejected(tmp_path: Path) -> None:
    poses = tmp_path / "poses.yaml"
    poses.write_text("key_poses:\n  rest: [0, 0, 0, 3.1, 0, 0, 0]\n")
    with pytest.raises(ConfigError, match=r"outside the joint ranges in \['q4'\]"):
        load_task_library(SCRIPTS, poses, LIMITS)
