"""Forward kinematics and joint Jacobians of the 7-DoF arm.

The numpy API (pipeline.core.arm.chain) and its compiled kernel.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.core.arm.chain import (
    arm_points_jacobian,
    axis_rotation,
    forward_kinematics,
    point_jacobian,
    points_and_jacobian,
)
from pipeline.core.arm.geometry import JOINT_AXIS, ArmGeometry
from pipeline.core.arm.kernel import EXACT, FMA, Kernel, workspace
from pipeline.core.markers.chain import MarkerChain
from pipeline.core.markers.models import RigidSupportMarkerModel
from testkit.arm_synthetic import LIMITS, subject_params

FLAVOURS = {"exact": EXACT, "fma": FMA}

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
    for k, (jtype, offset) in enumerate(zip(joint_types, placements, strict=True)):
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


# ----------------------------------------------------------------------------- the compiled kernel


def _pose_batch(kernel: Kernel, q: np.ndarray, geometry: ArmGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(q)
    points, frames, axes = np.empty((n, 4, 3)), np.empty((n, 3, 3, 3)), np.empty((n, 7, 3))
    kernel.pose_batch(q, geometry.l_ua_mm, geometry.l_fa_mm, geometry.l_hand_mm, np.asarray(geometry.shoulder_mm),
                      points, frames, axes)
    return points, frames, axes


def _markers(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Segment index (m,) and segment-local positions (m, 3) of a few markers."""
    return np.repeat(np.arange(3), [6, 6, 4]).astype(np.int64), rng.normal(0.0, 60.0, (16, 3))


def test_fused_kinematics_match_the_core(rng) -> None:
    geometry = ArmGeometry(300.0, 260.0, 80.0, (180.0, -60.0, 110.0))
    q = rng.uniform(-1.5, 1.5, size=(40, 7))
    pts, J = points_and_jacobian(q, geometry)
    pose = forward_kinematics(q, geometry)
    assert_allclose(pts, pose.points_mm, atol=1e-9)
    assert_allclose(J, arm_points_jacobian(pose), atol=1e-9)


@pytest.mark.parametrize("flavour", sorted(FLAVOURS))
def test_every_flavour_matches_the_numpy_api(flavour: str, rng: np.random.Generator) -> None:
    kernel = FLAVOURS[flavour]
    geometry = ArmGeometry(305.0, 255.0, 82.0, (175.0, -58.0, 108.0))
    q = rng.uniform(-np.pi, np.pi, size=(60, 7))
    pose = forward_kinematics(q, geometry)
    points, frames, axes = _pose_batch(kernel, q, geometry)
    assert_allclose(points, pose.points_mm, atol=1e-9)
    assert_allclose(frames, pose.frames, atol=1e-12)
    assert_allclose(axes, pose.joint_axes, atol=1e-12)
    points, J = np.empty((60, 4, 3)), np.zeros((60, 4, 3, 7))
    kernel.arm_points_jacobian_batch(q, geometry.l_ua_mm, geometry.l_fa_mm, geometry.l_hand_mm,
                                     np.asarray(geometry.shoulder_mm), points, J)
    assert_allclose(points, pose.points_mm, atol=1e-9)
    assert_allclose(J, arm_points_jacobian(pose), atol=1e-9)


def test_kernel_rotations_are_the_product_of_the_joint_rotations(rng: np.random.Generator) -> None:
    q = rng.uniform(-np.pi, np.pi, size=7)
    work = np.empty((8, 3, 3))
    FMA.rotations(q, work)
    R = np.eye(3)
    for k in range(7):
        assert_allclose(work[k], R, atol=1e-14)
        R = R @ axis_rotation(JOINT_AXIS[k], q[k])
    assert_allclose(work[7], R, atol=1e-14)


@pytest.mark.parametrize("flavour", sorted(FLAVOURS))
def test_kernel_batch_equals_one_pose_at_a_time(flavour: str, rng: np.random.Generator) -> None:
    kernel = FLAVOURS[flavour]
    seg, local = _markers(rng)
    t = np.array([170.0, -50.0, 100.0])
    q = rng.uniform(-np.pi, np.pi, size=(25, 7))
    pos, J = np.empty((25, 16, 3)), np.zeros((25, 16, 3, 7))
    kernel.attached_points_batch(q, seg, local, 290.0, 270.0, t, pos, J)
    work, origins, axes = workspace()
    rotations, centres = np.empty((8, 3, 3)), np.empty((3, 3))
    for k in range(len(q)):
        pos_k, J_k = np.empty((16, 3)), np.zeros((16, 3, 7))
        kernel.attached_points(q[k], seg, local, 290.0, 270.0, t, work, origins, axes, pos_k, J_k, True)
        assert_array_equal(pos[k], pos_k)
        assert_array_equal(J[k], J_k)
        # The workspaces hold this pose's rotations and joint centres afterwards.
        kernel.rotations(q[k], rotations)
        assert_array_equal(work, rotations)
        kernel.joint_origins(rotations, 290.0, 270.0, t, centres)
        assert_array_equal(origins, centres)
    # A point at (0, l, 0) on a segment is its distal joint centre (the hand centre for the hand):
    # the arm's points are the special case of attached points.
    points, _, _ = _pose_batch(kernel, q, ArmGeometry(290.0, 270.0, 80.0, tuple(t)))
    on_axis = np.zeros((3, 3))
    on_axis[:, 1] = (290.0, 270.0, 80.0)
    ends = np.empty((25, 3, 3))
    kernel.attached_points_batch(q, np.arange(3, dtype=np.int64), on_axis, 290.0, 270.0, t, ends,
                                 np.zeros((25, 3, 3, 7)))
    assert_allclose(ends, points[:, 1:], atol=1e-9)


def test_the_flavours_are_compiled_apart(rng: np.random.Generator) -> None:
    """Strict IEEE and matmul-order FMA round differently: neither is the other's cached code."""
    q = rng.uniform(-np.pi, np.pi, size=(500, 7))
    geometry = ArmGeometry()
    frames = {name: _pose_batch(kernel, q, geometry)[1] for name, kernel in FLAVOURS.items()}
    for a, b in (("exact", "fma"),):
        assert np.any(frames[a] != frames[b]), (a, b)
        assert_allclose(frames[a], frames[b], atol=1e-14)


def test_point_jacobian_of_markers_matches_central_differences(rng: np.random.Generator) -> None:
    seg, local = _markers(rng)
    t = np.array([170.0, -50.0, 100.0])
    q = rng.uniform(-1.5, 1.5, size=(10, 7))
    pos, J = np.empty((10, 16, 3)), np.zeros((10, 16, 3, 7))
    EXACT.attached_points_batch(q, seg, local, 290.0, 270.0, t, pos, J)
    h = 1e-6
    fd = np.empty_like(J)
    for i, e in enumerate(np.eye(7)):
        plus, minus = np.empty_like(pos), np.empty_like(pos)
        EXACT.attached_points_batch(q + h * e, seg, local, 290.0, 270.0, t, plus, np.zeros_like(J))
        EXACT.attached_points_batch(q - h * e, seg, local, 290.0, 270.0, t, minus, np.zeros_like(J))
        fd[..., i] = (plus - minus) / (2 * h)
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(fd))
    # Joints downstream of a marker's segment do not move it.
    for g, n_joints in enumerate((3, 5, 7)):
        assert np.all(J[:, seg == g, :, n_joints:] == 0.0)


def test_point_jacobian_rejects_points_that_do_not_fit_the_poses() -> None:
    pose = forward_kinematics(np.zeros((2, 7)), ArmGeometry())
    with pytest.raises(ValueError, match="do not fit"):
        point_jacobian(pose, np.zeros((3, 1, 3)), 2)
    with pytest.raises(ValueError, match="do not fit"):
        point_jacobian(pose, np.zeros((2, 1, 3)), 7)


def test_compiled_model_matches_the_core_marker_model(rng) -> None:
    model = RigidSupportMarkerModel()
    params = subject_params(rng)
    chain = MarkerChain.from_model(model, params)
    q = rng.uniform(LIMITS[:, 0], LIMITS[:, 1], (40, 7))
    markers, jac = chain.predict(q)
    assert_allclose(markers, model.predict(q, params), atol=1e-9)
    assert_allclose(jac, model.jacobian_q(q, params), atol=1e-9)
