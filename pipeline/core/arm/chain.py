"""The 7-DoF dummy-human arm: forward kinematics and joint Jacobians.

Conventions follow ``shared/ARM_MODEL.md`` (right arm, chest-plate base frame,
x lateral, y anterior, z up; zero pose = arm extended forward and horizontal):

* upper arm ``R_ua = Ry(q1) Rz(q2) Rx(q3)`` about the shoulder centre,
* forearm   ``R_fa = R_ua Rz(q4) Ry(q5)`` about the elbow,
* hand      ``R_h  = R_fa Rx(q6) Rz(q7)`` about the wrist,

elbow at ``shoulder + R_ua (0, l_ua, 0)``, wrist ``l_fa`` further along the
forearm's local y, hand centre ``l_hand`` further along the hand's local y.

Every function is vectorised over a leading batch of poses. Lengths are in mm
and angles in rad throughout; array shapes are given in the docstrings.

The numbers come from the compiled kernel :mod:`pipeline.core.arm.kernel`
(its :data:`~pipeline.core.arm.kernel.FMA` flavour, which rounds the rotation
chain as numpy's ``R @ axis_rotation(...)`` does); this module is its numpy
face: argument checks, allocation and the :class:`ArmPose` container.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.arm.geometry import JOINT_CENTRE, N_JOINTS, ArmGeometry, as_joint_array
from pipeline.core.arm.kernel import EXACT, FMA
from pipeline.core.vocabulary.types import FloatArray

__all__ = [
    "ArmPose",
    "arm_points_jacobian",
    "axis_rotation",
    "forward_kinematics",
    "point_jacobian",
    "points_and_jacobian",
]


def axis_rotation(axis: int, angle_rad: float | FloatArray) -> FloatArray:
    """Right-handed rotation matrices about a coordinate axis.

    Parameters
    ----------
    axis : int
        0 for x, 1 for y, 2 for z.
    angle_rad : float or array, shape (...)
        Rotation angles.

    Returns
    -------
    R : array, shape (..., 3, 3)
    """
    angle_rad = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(angle_rad.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


@dataclass(frozen=True)
class ArmPose:
    """Forward kinematics of a batch of poses.

    Attributes
    ----------
    points_mm : array, shape (n, 4, 3)
        Shoulder, elbow, wrist and hand-centre positions
        (:data:`~pipeline.core.arm.geometry.POINT_NAMES`).
    frames : array, shape (n, 3, 3, 3)
        Rotation of the upper-arm, forearm and hand frames
        (:data:`~pipeline.core.arm.geometry.SEGMENT_NAMES`) with respect to the base.
    joint_axes : array, shape (n, 7, 3)
        World direction of each joint's rotation axis.
    joint_origins_mm : array, shape (n, 7, 3)
        A point on each joint's axis (shoulder, elbow or wrist centre).
    """

    points_mm: FloatArray
    frames: FloatArray
    joint_axes: FloatArray
    joint_origins_mm: FloatArray

    @property
    def shoulder_mm(self) -> FloatArray:
        """Shoulder centres, shape (n, 3)."""
        return self.points_mm[:, 0]

    @property
    def elbow_mm(self) -> FloatArray:
        """Elbow centres, shape (n, 3)."""
        return self.points_mm[:, 1]

    @property
    def wrist_mm(self) -> FloatArray:
        """Wrist centres, shape (n, 3)."""
        return self.points_mm[:, 2]

    @property
    def hand_mm(self) -> FloatArray:
        """Hand centres, shape (n, 3)."""
        return self.points_mm[:, 3]


def forward_kinematics(q_rad: FloatArray, geometry: ArmGeometry) -> ArmPose:
    """Forward kinematics of the 7-DoF chain for a batch of poses.

    Parameters
    ----------
    q_rad : array, shape (n, 7) or (7,)
        Joint angles.
    geometry : ArmGeometry
        Segment lengths and shoulder position.

    Returns
    -------
    ArmPose
        Points, segment frames and joint axes, each with a leading axis of n.
    """
    q = as_joint_array(q_rad)
    n = q.shape[0]
    points = np.empty((n, 4, 3))
    frames = np.empty((n, 3, 3, 3))
    axes = np.empty((n, N_JOINTS, 3))
    FMA.pose_batch(q, float(geometry.l_ua_mm), float(geometry.l_fa_mm), float(geometry.l_hand_mm),
                   np.asarray(geometry.shoulder_mm, dtype=np.float64), points, frames, axes)
    # Joint j's axis passes through the shoulder, elbow or wrist centre (points 0, 1, 2).
    origins = points[:, list(JOINT_CENTRE)]
    return ArmPose(points_mm=points, frames=frames, joint_axes=axes, joint_origins_mm=origins)


def point_jacobian(pose: ArmPose, points_mm: FloatArray, last_joint: int) -> FloatArray:
    """Jacobian of points rigidly attached to a segment with respect to q.

    For a revolute joint with unit axis ``a`` through ``o``, a point ``p``
    downstream of it moves as ``dp/dq = a x (p - o)``; joints after
    ``last_joint`` do not move the point.

    Parameters
    ----------
    pose : ArmPose
        Forward kinematics of the n poses.
    points_mm : array, shape (n, m, 3)
        Points fixed to the segment moved by joints ``0..last_joint``.
    last_joint : int
        Index (0-based) of the last joint that moves the segment.

    Returns
    -------
    J : array, shape (n, m, 3, 7)
        ``J[k, j, :, i] = d points[k, j] / d q_i`` in mm/rad.

    Raises
    ------
    ValueError
        If the points are not one row per pose, or ``last_joint`` is not a joint.
    """
    n, m, _ = points_mm.shape
    # The compiled loop does not check bounds: check the shapes here.
    if pose.joint_axes.shape[0] != n or not 0 <= last_joint < N_JOINTS:
        raise ValueError(f"points of shape {points_mm.shape} and last_joint {last_joint} do not fit "
                         f"{pose.joint_axes.shape[0]} poses of a {N_JOINTS}-joint chain")
    J = np.zeros((n, m, 3, N_JOINTS))
    FMA.lever_jacobian_batch(np.ascontiguousarray(pose.joint_axes, dtype=np.float64),
                             np.ascontiguousarray(pose.joint_origins_mm, dtype=np.float64),
                             np.ascontiguousarray(points_mm, dtype=np.float64), int(last_joint) + 1, J)
    return J


def arm_points_jacobian(pose: ArmPose) -> FloatArray:
    """Jacobian of the elbow, wrist and hand-centre positions with respect to q.

    Returns
    -------
    J : array, shape (n, 4, 3, 7)
        In the order of :data:`~pipeline.core.arm.geometry.POINT_NAMES` (the shoulder row is zero).
    """
    n = pose.points_mm.shape[0]
    J = np.zeros((n, 4, 3, N_JOINTS))
    J[:, 1:2] = point_jacobian(pose, pose.points_mm[:, 1:2], 2)
    J[:, 2:3] = point_jacobian(pose, pose.points_mm[:, 2:3], 4)
    J[:, 3:4] = point_jacobian(pose, pose.points_mm[:, 3:4], 6)
    return J


def points_and_jacobian(q_rad: FloatArray, geometry: ArmGeometry) -> tuple[FloatArray, FloatArray]:
    """Arm points and their Jacobians for a batch of poses (the planner's).

    Computed by the :data:`~pipeline.core.arm.kernel.EXACT` flavour of the kernel.

    Parameters
    ----------
    q_rad : array, shape (m, 7)
    geometry : ArmGeometry

    Returns
    -------
    points_mm : array, shape (m, 4, 3)
        Shoulder, elbow, wrist, hand centre.
    jacobian : array, shape (m, 4, 3, 7)
        ``d points / d q`` (mm/rad); the shoulder row is zero.
    """
    q = as_joint_array(q_rad)
    points = np.empty((q.shape[0], 4, 3))
    J = np.zeros((q.shape[0], 4, 3, N_JOINTS))
    EXACT.arm_points_jacobian_batch(q, float(geometry.l_ua_mm), float(geometry.l_fa_mm), float(geometry.l_hand_mm),
                                    np.asarray(geometry.shoulder_mm, dtype=np.float64), points, J)
    return points, J
