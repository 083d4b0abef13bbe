"""Cluster marker models (pipeline.core.markers.clusters): the ISB thorax frame, an elbow from one epicondyle."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.markers.clusters import elbow_from_lateral, isb_thorax_frame
from pipeline.core.vocabulary.errors import DataError


def test_the_isb_thorax_frame_takes_isb_axes_to_the_projects() -> None:
    """ISB's Z (right), X (forward), Y (up) become x, y, z; a turned and shifted thorax gives the turned frame."""
    ij, c7 = np.array([0.0, 0.0, 0.0]), np.array([0.0, -140.0, 60.0])
    px, t8 = np.array([0.0, 30.0, -180.0]), np.array([0.0, -170.0, -180.0])
    R, o = isb_thorax_frame(ij, px, c7, t8)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_array_equal(o, ij)
    turn = Rotation.from_euler("zyx", [0.7, -0.2, 0.3]).as_matrix()
    shift = np.array([900.0, -300.0, 1250.0])
    R2, o2 = isb_thorax_frame(*(turn @ v + shift for v in (ij, px, c7, t8)))
    np.testing.assert_allclose(R2, turn, atol=1e-12)
    np.testing.assert_allclose(o2, shift, atol=1e-9)
    # A forward lean of the thorax's own long axis tilts the frame: y then points down-forward by the lean.
    R3, _ = isb_thorax_frame(ij, px + [0.0, 0.0, 0.0], c7, t8 + [0.0, 50.0, 0.0])
    assert R3[2, 2] < 1.0 - 1e-3 and np.isclose(np.linalg.det(R3), 1.0)
    with pytest.raises(DataError, match="thorax right"):
        isb_thorax_frame(ij, px, ij, t8)


def test_the_elbow_from_the_lateral_epicondyle_alone() -> None:
    """At a flexed static elbow the plane of the centres gives the axis; the centre is the inset along it."""
    q = np.array([0.3, -0.2, -0.7, 1.1, 0.4, 0.0, 0.0])
    pose = forward_kinematics(q, ArmGeometry(300.0, 260.0, 80.0, (170.0, -50.0, -30.0)))
    shoulder, elbow, wrist = pose.points_mm[0, :3]
    axis = pose.frames[0, 0][:, 2]  # the upper arm's z: medial to lateral
    found, found_axis = elbow_from_lateral(shoulder, elbow + 34.0 * axis, wrist, 34.0)
    np.testing.assert_allclose(found, elbow, atol=1e-6)
    np.testing.assert_allclose(found_axis, axis, atol=1e-8)
    straight = forward_kinematics(q * [1, 1, 1, 0.1, 1, 1, 1], ArmGeometry(300.0, 260.0, 80.0, (170.0, -50.0, -30.0)))
    s, e, w = straight.points_mm[0, :3]
    with pytest.raises(DataError, match=r"the arm bends 1\d deg at the elbow .*without a medial epicondyle"):
        elbow_from_lateral(s, e + 34.0 * straight.frames[0, 0][:, 2], w, 34.0)
