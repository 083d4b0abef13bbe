"""The 14-parameter rigid-support marker model and the chest-frame fit."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.arm.chain import axis_rotation, forward_kinematics
from pipeline.core.markers.models import CHEST_LAYOUT_MM, N_PARAMS, PARAM_NAMES, RigidSupportMarkerModel
from pipeline.core.markers.rigid import kabsch_frames, to_body_frame


@pytest.fixture
def model() -> RigidSupportMarkerModel:
    return RigidSupportMarkerModel()


def _perturbed(model: RigidSupportMarkerModel, rng: np.random.Generator) -> np.ndarray:
    p = model.nominal_params.copy()
    p += rng.normal(0.0, 5.0, N_PARAMS) * np.array([1, 1, 1, 1, 1, 1, 0.02, 1, 1, 0.02, 1, 1, 0.02, 1])
    return p


def test_sixteen_markers_and_fourteen_parameters(model: RigidSupportMarkerModel) -> None:
    assert model.n_markers == 16
    assert model.n_params == 14 == len(PARAM_NAMES)
    assert [len(range(16)[s]) for s in model.support_slices.values()] == [6, 6, 4]


def test_jacobian_q_matches_central_differences(model: RigidSupportMarkerModel, rng: np.random.Generator) -> None:
    q = rng.uniform(-1.5, 1.5, (10, 7))
    p = _perturbed(model, rng)
    J = model.jacobian_q(q, p)
    h = 1e-6
    fd = np.stack([(model.predict(q + h * e, p) - model.predict(q - h * e, p)) / (2 * h) for e in np.eye(7)], -1)
    assert J.shape == (10, 16, 3, 7)
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(fd))


def test_jacobian_params_matches_central_differences(model: RigidSupportMarkerModel, rng: np.random.Generator) -> None:
    q = rng.uniform(-1.5, 1.5, (10, 7))
    p = _perturbed(model, rng)
    J = model.jacobian_params(q, p)
    h = 1e-6
    fd = np.stack(
        [(model.predict(q, p + h * e) - model.predict(q, p - h * e)) / (2 * h) for e in np.eye(N_PARAMS)], -1
    )
    assert J.shape == (10, 16, 3, 14)
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(fd))


def test_supports_ride_on_their_segments(model: RigidSupportMarkerModel, rng: np.random.Generator) -> None:
    """Each support keeps its distances to its own segment's joint centre."""
    p = model.nominal_params
    q = rng.uniform(-1.5, 1.5, (30, 7))
    markers, pose = model.predict_with_pose(q, p)
    for i, support in enumerate(("upper_arm", "forearm", "hand")):
        local = to_body_frame(markers[:, model.support_slices[support]], pose.frames[:, i], pose.points_mm[:, i])
        assert_allclose(local, np.broadcast_to(local[0], local.shape), atol=1e-9)


def test_kabsch_recovers_pose_with_a_missing_marker(rng: np.random.Generator) -> None:
    R = axis_rotation(2, rng.uniform(-1, 1, 5)) @ axis_rotation(0, rng.uniform(-1, 1, 5))
    o = rng.normal(0, 300, (5, 3))
    markers = np.einsum("nij,mj->nmi", R, CHEST_LAYOUT_MM) + o[:, None]
    markers[1, 2] = np.nan
    markers[4, :2] = np.nan  # only two left: no frame
    R_fit, o_fit = kabsch_frames(markers, CHEST_LAYOUT_MM)
    assert_allclose(R_fit[:4], R[:4], atol=1e-12)
    assert_allclose(o_fit[:4], o[:4], atol=1e-9)
    assert np.isnan(R_fit[4]).all() and np.isnan(o_fit[4]).all()


def test_geometry_follows_parameters(model: RigidSupportMarkerModel) -> None:
    p = model.nominal_params.copy()
    p[:5] = [310, 255, 1, 2, 3]
    g = model.geometry(p)
    pose = forward_kinematics(np.zeros(7), g)
    assert_allclose(pose.hand_mm[0], [1, 2 + 310 + 255 + 80, 3])
