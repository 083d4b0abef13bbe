"""Fused forward kinematics + point Jacobians for the planner's inner loop (numba).

Same chain and conventions as :func:`pipeline.core.arm.forward_kinematics`
and :func:`pipeline.core.arm.arm_points_jacobian` (tests check they agree to
1e-9 mm); hand-written because the planner calls it thousands of times per
scenario on ~60 poses, where the general vectorised NumPy version spends its
time in small-array overhead (about 0.5 ms per call against ~10 us here).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.core.arm import JOINT_AXIS, ArmGeometry
from pipeline.core.types import FloatArray

_AXES = np.asarray(JOINT_AXIS, dtype=np.int64)


@njit(cache=True, fastmath=False)
def _fk_jac(q, l_ua, l_fa, l_h, shoulder, axes):  # pragma: no cover - compiled
    m = q.shape[0]
    pts = np.zeros((m, 4, 3))
    jac = np.zeros((m, 4, 3, 7))
    ax = np.zeros((7, 3))
    org_idx = (0, 0, 0, 1, 1, 2, 2)
    last = (0, 2, 4, 6)
    for k in range(m):
        R = np.eye(3)
        cols = np.zeros((3, 3))  # R after joints 2, 4, 6: local y column
        for i in range(7):
            a = axes[i]
            for r in range(3):
                ax[i, r] = R[r, a]
            c = np.cos(q[k, i])
            s = np.sin(q[k, i])
            # R <- R @ Rot(axis a, q)
            i1 = (a + 1) % 3
            i2 = (a + 2) % 3
            for r in range(3):
                x1 = R[r, i1]
                x2 = R[r, i2]
                R[r, i1] = c * x1 + s * x2
                R[r, i2] = -s * x1 + c * x2
            if i == 2:
                for r in range(3):
                    cols[0, r] = R[r, 1]
            elif i == 4:
                for r in range(3):
                    cols[1, r] = R[r, 1]
            elif i == 6:
                for r in range(3):
                    cols[2, r] = R[r, 1]
        for r in range(3):
            pts[k, 0, r] = shoulder[r]
            pts[k, 1, r] = shoulder[r] + l_ua * cols[0, r]
            pts[k, 2, r] = pts[k, 1, r] + l_fa * cols[1, r]
            pts[k, 3, r] = pts[k, 2, r] + l_h * cols[2, r]
        for p in range(1, 4):
            for i in range(last[p] + 1):
                o = org_idx[i]
                dx = pts[k, p, 0] - pts[k, o, 0]
                dy = pts[k, p, 1] - pts[k, o, 1]
                dz = pts[k, p, 2] - pts[k, o, 2]
                jac[k, p, 0, i] = ax[i, 1] * dz - ax[i, 2] * dy
                jac[k, p, 1, i] = ax[i, 2] * dx - ax[i, 0] * dz
                jac[k, p, 2, i] = ax[i, 0] * dy - ax[i, 1] * dx
    return pts, jac


def points_and_jacobian(q_rad: FloatArray, geometry: ArmGeometry) -> tuple[FloatArray, FloatArray]:
    """Arm points and their Jacobians for a batch of poses.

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
    q = np.ascontiguousarray(np.atleast_2d(q_rad), dtype=np.float64)
    return _fk_jac(q, float(geometry.l_ua_mm), float(geometry.l_fa_mm), float(geometry.l_hand_mm),
                   np.asarray(geometry.shoulder_mm, dtype=np.float64), _AXES)
