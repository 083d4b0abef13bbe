"""The 7-DoF arm's vocabulary: joint and point conventions and the segment lengths (no computation).

Conventions follow ``shared/ARM_MODEL.md`` (right arm, chest-plate base frame,
x lateral, y anterior, z up): joint ``i`` (``q[i]``) turns about local axis
:data:`JOINT_AXIS` ``[i]`` at the centre :data:`JOINT_CENTRE` ``[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.vocabulary.types import FloatArray

N_JOINTS = 7


# Local rotation axis of each joint (ARM_MODEL.md table): 0 = x, 1 = y, 2 = z.
JOINT_AXIS = (1, 2, 0, 2, 1, 0, 2)


#: Centre of each joint's axis: 0 shoulder, 1 elbow, 2 wrist.
JOINT_CENTRE = (0, 0, 0, 1, 1, 2, 2)


def as_joint_array(q_rad: FloatArray) -> FloatArray:
    """q as a contiguous float64 array of shape (n, 7).

    Raises
    ------
    ValueError
        If q does not have 7 columns.
    """
    q = np.ascontiguousarray(np.atleast_2d(q_rad), dtype=np.float64)
    if q.ndim != 2 or q.shape[-1] != N_JOINTS:
        raise ValueError(f"q_rad must have 7 columns, got shape {q.shape}")
    return q


#: Names of the arm's points, in the order of :attr:`pipeline.core.arm.chain.ArmPose.points_mm`.
POINT_NAMES = ("shoulder", "elbow", "wrist", "hand")


#: Segment frames, in the order of :attr:`pipeline.core.arm.chain.ArmPose.frames`.
SEGMENT_NAMES = ("upper_arm", "forearm", "hand")


@dataclass(frozen=True)
class ArmGeometry:
    """Segment lengths and shoulder placement of one arm (mm).

    Attributes
    ----------
    l_ua_mm, l_fa_mm, l_hand_mm : float
        Upper-arm, forearm and wrist-to-hand-centre lengths.
    shoulder_mm : array, shape (3,)
        Shoulder centre in the chest-plate frame (the offset ``t``).
    """

    l_ua_mm: float = 300.0
    l_fa_mm: float = 260.0
    l_hand_mm: float = 80.0
    shoulder_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
