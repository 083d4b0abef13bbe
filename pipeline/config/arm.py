"""The dummy-human arm shared by every stage (see shared/ARM_MODEL.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.config.checks import require
from pipeline.core.vocabulary.types import FloatArray


@dataclass
class ArmConfig:
    """Arm dimensions and joint ranges ``D_q`` used by calibrate, identify, synth and plan."""

    hand_length_mm: float = 80.0  # wrist to hand centre; fixed, not calibrated
    # Joint ranges of motion D_q (rad), [low, high] for q1..q7.
    joint_limits_rad: list[list[float]] = field(
        default_factory=lambda: [
            [-3.0, 1.5],  # q1 shoulder, about the forward axis
            [-1.8, 1.6],  # q2 shoulder, horizontal swing
            [-1.7, 1.7],  # q3 shoulder, elevation / depression
            [-0.3, 2.7],  # q4 elbow flexion / extension
            [-2.2, 1.2],  # q5 pronation / supination
            [-1.3, 1.3],  # q6 wrist flexion / extension
            [-0.7, 1.0],  # q7 radial / ulnar deviation
        ]
    )

    def __post_init__(self) -> None:
        require(self.hand_length_mm > 0, "arm.hand_length_mm", self.hand_length_mm, "must be > 0")
        limits = np.asarray(self.joint_limits_rad, dtype=float)
        require(
            limits.shape == (7, 2) and bool(np.all(limits[:, 0] < limits[:, 1])),
            "arm.joint_limits_rad", self.joint_limits_rad, "must be 7 [low, high] pairs with low < high",
        )

    def limits_rad(self) -> tuple[FloatArray, FloatArray]:
        """``D_q`` as (lower, upper), shape (7,) each, rad."""
        limits = np.asarray(self.joint_limits_rad, dtype=float)
        return limits[:, 0].copy(), limits[:, 1].copy()
