"""Forward kinematics and joint Jacobians of the 7-DoF arm (pipeline.core.arm)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.arm import ArmGeometry, arm_points_jacobian, axis_rotation, forward_kinematics

# Paper Table 1 (rad) and the hand positions ARM_MODEL.md gives for them (mm).
TABLE1 = {
    "T1": ([-0.31, -0.58, -0.8, 0.47, -1.23, 0.22, 0.65], [-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15],
           (191, 404, -401), (-254, 464, -311)),
    "T2": ([0.09, -0.79, -0.62, 0.65, -1.50, 0.06, 0.76], [0.65, -0.40, 0.07, 0.79, -1.32, 0.87, 0.63],
           (122, 433, -376), (-42, 534, 31)),
    "T3": ([-0.48, -0.07, -0.71, 0.03, -0.86, 0.52, 0.47], [-1.67, -0.68, -0.33, -0.21, -0.09, -0.26, 0.52],
           (164, 471, -374), (184, 437, 413)),
    "T4": ([-0.28, -0.86, -0.92, 0.86, -1.52, -0.12, 0.77], [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59],
           (165, 353, -410), (-120, 225, 25)),
}


@pytest.mark.parametrize("task", sorted(TABLE1))
def test_table1_poses_put_the_hand_where_arm_model_says(task: str) -> None:
    q0, qf, hand0, handf = TABLE1[task]
    pose = forward_kinematics(np.array([q0, qf]), ArmGeometry(300.0, 260.0, 80.0))
    assert_allclose(pose.hand_mm, np.array([hand0, handf], dtype=float), atol=0.5)


def test_zero_pose_points_forward() -> None:
    pose = forward_kinematics(np.zeros(7), ArmGeometry(300.0, 260.0, 80.0, (10.0, 20.0, 30.0)))
    assert_allclose(pose.points_mm[0], [[10, 20, 30], [10, 320, 30], [10, 580, 30], [10, 660, 30]])
    assert_allclose(pose.frames[0], np.broadcast_to(np.eye(3), (3, 3, 3)))


def test_rotations_are_right_handed() -> None:
    # +90 deg about z maps x to y.
    assert_allclose(axis_rotation(2, np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    assert_allclose(axis_rotation(0, np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    assert_allclose(axis_rotation(1, np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_point_jacobian_matches_central_differences(rng: np.random.Generator) -> None:
    geometry = ArmGeometry(310.0, 250.0, 85.0, (150.0, -40.0, 90.0))
    q = rng.uniform(-1.5, 1.5, size=(20, 7))
    J = arm_points_jacobian(forward_kinematics(q, geometry))
    h = 1e-6
    fd = np.stack(
        [
            (forward_kinematics(q + h * e, geometry).points_mm - forward_kinematics(q - h * e, geometry).points_mm)
            / (2 * h)
            for e in np.eye(7)
        ],
        axis=-1,
    )
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(fd))


def test_rejects_wrong_number_of_joints() -> None:
    with pytest.raises(ValueError, match="7 columns"):
        forward_kinematics(np.zeros((3, 6)), ArmGeometry())


def test_matches_pinocchio_on_random_poses(rng: np.random.Generator) -> None:
    pin = pytest.importorskip("pinocchio")
    geometry = ArmGeometry(295.0, 265.0, 78.0, (170.0, -55.0, 105.0))
    model = pin.Model()
    placements = [geometry.shoulder_mm, (0, 0, 0), (0, 0, 0), (0, geometry.l_ua_mm, 0), (0, 0, 0),
                  (0, geometry.l_fa_mm, 0), (0, 0, 0)]
    joint_types = [pin.JointModelRY, pin.JointModelRZ, pin.JointModelRX, pin.JointModelRZ,
                   pin.JointModelRY, pin.JointModelRX, pin.JointModelRZ]
    parent = 0
    ids = []
    for k, (jtype, offset) in enumerate(zip(joint_types, placements)):
        parent = model.addJoint(parent, jtype(), pin.SE3(np.eye(3), np.array(offset, dtype=float)), f"q{k + 1}")
        ids.append(parent)
    model.addFrame(pin.Frame("hand", ids[-1], 0, pin.SE3(np.eye(3), np.array([0.0, geometry.l_hand_mm, 0.0])),
                             pin.FrameType.OP_FRAME))
    data = model.createData()
    q = rng.uniform(-np.pi, np.pi, size=(50, 7))
    ours = forward_kinematics(q, geometry)
    hand_id = model.getFrameId("hand")
    for k in range(len(q)):
        pin.forwardKinematics(model, data, q[k])
        pin.updateFramePlacements(model, data)
        # Positions in mm: 1e-9 m = 1e-6 mm.
        assert_allclose(data.oMi[ids[3]].translation, ours.elbow_mm[k], atol=1e-6)
        assert_allclose(data.oMi[ids[5]].translation, ours.wrist_mm[k], atol=1e-6)
        assert_allclose(data.oMf[hand_id].translation, ours.hand_mm[k], atol=1e-6)
        assert_allclose(data.oMi[ids[2]].rotation, ours.frames[k, 0], atol=1e-12)
        assert_allclose(data.oMi[ids[4]].rotation, ours.frames[k, 1], atol=1e-12)
        assert_allclose(data.oMi[ids[6]].rotation, ours.frames[k, 2], atol=1e-12)
