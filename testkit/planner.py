"""The planner tests' set-up: the dummy human, the planner's options, joint ranges and the paper's Table 1 poses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.config.plan import PlanConfig
from pipeline.core.arm.geometry import ArmGeometry

#: The dummy human of the planner (ARM_MODEL.md lengths, plan.shoulder_mm default).
GEOMETRY = ArmGeometry(300.0, 260.0, 80.0, (180.0, -60.0, 110.0))
#: The planner's options for the math tests: the defaults, joint ranges not shrunk.
SETTINGS = replace(PlanConfig(), limit_margin_rad=0.0)
LIMITS = np.array([[-3.0, 1.5], [-1.8, 1.6], [-1.7, 1.7], [-0.3, 2.7], [-2.2, 1.2], [-1.3, 1.3], [-0.7, 1.0]])
#: Paper Table 1.
POSES = {
    "T1": ([-0.31, -0.58, -0.8, 0.47, -1.23, 0.22, 0.65], [-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15]),
    "T2": ([0.09, -0.79, -0.62, 0.65, -1.50, 0.06, 0.76], [0.65, -0.40, 0.07, 0.79, -1.32, 0.87, 0.63]),
    "T3": ([-0.48, -0.07, -0.71, 0.03, -0.86, 0.52, 0.47], [-1.67, -0.68, -0.33, -0.21, -0.09, -0.26, 0.52]),
    "T4": ([-0.28, -0.86, -0.92, 0.86, -1.52, -0.12, 0.77], [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59]),
}


def poses(task: str) -> tuple[np.ndarray, np.ndarray]:
    q0, qf = POSES[task]
    return np.array(q0), np.array(qf)
