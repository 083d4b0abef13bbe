"""The joint-range presets conf/arm/{adl,wide}.yaml (pipeline/config/arm.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import ArmConfig, compose_config, resolve_config
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry


def _limits(*overrides: str) -> np.ndarray:
    return np.asarray(resolve_config(compose_config(list(overrides))).arm.joint_limits_rad)


def test_adl_is_the_default_and_the_schema_default() -> None:
    """arm=adl restates ArmConfig's defaults: a default run's settings (and outputs) do not change."""
    np.testing.assert_array_equal(_limits(), _limits("arm=adl"))
    np.testing.assert_array_equal(_limits(), np.asarray(ArmConfig().joint_limits_rad))


def test_wide_widens_the_shoulder_and_keeps_the_rest() -> None:
    adl, wide = _limits(), _limits("arm=wide")
    assert np.all(wide[:, 0] <= adl[:, 0]) and np.all(wide[:, 1] >= adl[:, 1])  # contains adl
    assert np.all(wide[:3, 0] < adl[:3, 0])  # abduction, horizontal abduction, extension reach further
    np.testing.assert_array_equal(wide[3:], adl[3:])  # elbow, forearm, wrist as adl


def test_wide_holds_the_shoulder_poses_of_its_source() -> None:
    """The AAOS ranges the preset cites, as poses of the chain: each inside arm=wide, outside arm=adl."""
    low_adl, low_wide = _limits()[:, 0], _limits("arm=wide")[:, 0]
    hanging = -np.pi / 2
    poses = {  # (q1, q2, q3) of each range's end
        "abduction 180 deg": (-np.pi, 0.0, hanging),
        "extension 60 deg": (0.0, 0.0, hanging - np.radians(60)),
        "horizontal abduction 45 deg": (0.0, -np.radians(135), 0.0),
    }
    elbow = {name: forward_kinematics(np.array([*q, 0, 0, 0, 0]), ArmGeometry()).elbow_mm[0]
             for name, q in poses.items()}
    # The poses are what their names say (shared/ARM_MODEL.md: x right, y forward, z up; upper arm 300 mm).
    np.testing.assert_allclose(elbow["abduction 180 deg"], [0, 0, 300], atol=1e-9)
    np.testing.assert_allclose(elbow["extension 60 deg"], [0, -300 * np.sin(np.radians(60)), -150], atol=1e-9)
    np.testing.assert_allclose(elbow["horizontal abduction 45 deg"], [300 / np.sqrt(2), -300 / np.sqrt(2), 0],
                               atol=1e-9)
    for name, q in poses.items():
        q = np.asarray(q)
        assert np.all(q >= low_wide[:3]), name
        assert np.any(q < low_adl[:3]), name


@pytest.mark.parametrize("preset", ["adl", "wide"])
def test_the_old_keys_still_override_a_preset(preset: str) -> None:
    limits = "[[-3.0,1.5],[-1.8,1.6],[-2.6,1.7],[-0.3,2.7],[-2.2,1.2],[-1.3,1.3],[-0.7,1.0]]"
    cfg = resolve_config(compose_config([f"arm={preset}", f"arm.joint_limits_rad={limits}", "arm.hand_length_mm=90"]))
    assert cfg.arm.joint_limits_rad[2] == [-2.6, 1.7] and cfg.arm.hand_length_mm == 90.0
