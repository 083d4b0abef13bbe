"""Functional joint centres (pipeline.core.markers.functional_joints): the point two tracked segments carry together."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from pipeline.core.markers.functional_joints import shared_point

CENTRE = np.array([160.0, -40.0, 10.0])  # the true joint centre, static coordinates (mm)


def two_segments(rotations_b: np.ndarray, rng: np.random.Generator, moving_a: bool = True):
    """Poses (relative to the static trial) of two segments that turn about CENTRE: R_a p + o_a = R_b p + o_b there."""
    n = len(rotations_b)
    R_a = Rotation.from_rotvec(rng.normal(0.0, 0.4, (n, 3))).as_matrix() if moving_a else np.tile(np.eye(3), (n, 1, 1))
    shift = rng.normal(0.0, 20.0, (n, 3))  # the pair also moves as a whole
    o_a = CENTRE + shift - np.einsum("nij,j->ni", R_a, CENTRE)
    R_b = np.einsum("nij,njk->nik", R_a, rotations_b)
    o_b = CENTRE + shift - np.einsum("nij,j->ni", R_b, CENTRE)
    return R_a, o_a, R_b, o_b


def test_a_ball_joint_centre_is_found_from_a_wrong_first_guess(rng: np.random.Generator) -> None:
    rel = Rotation.from_rotvec(rng.normal(0.0, 0.6, (300, 3))).as_matrix()
    R_a, o_a, R_b, o_b = two_segments(rel, rng)
    prior = CENTRE + np.array([25.0, -15.0, 30.0])
    exact = shared_point(R_a, o_a, R_b, o_b, prior, ridge=0.0)
    assert_allclose(exact.point_mm, CENTRE, atol=1e-9)
    assert exact.mismatch_mm < 1e-9 < exact.mismatch_prior_mm and exact.n_frames == 300
    # The default ridge pulls only weakly toward the first guess: within 0.5 % of its 42 mm error.
    ridged = shared_point(R_a, o_a, R_b, o_b, prior)
    assert np.linalg.norm(ridged.point_mm - CENTRE) < 0.005 * np.linalg.norm(prior - CENTRE)
    assert abs(ridged.shift_mm - np.linalg.norm(prior - CENTRE)) < 0.25


def test_a_hinge_leaves_the_position_along_its_axis_to_the_first_guess(rng: np.random.Generator) -> None:
    axis = np.array([0.0, 0.0, 1.0])
    rel = Rotation.from_rotvec(np.outer(rng.uniform(0.0, 2.2, 200), axis)).as_matrix()
    R_a, o_a, R_b, o_b = two_segments(rel, rng, moving_a=False)
    prior = CENTRE + np.array([12.0, -9.0, 20.0])
    found = shared_point(R_a, o_a, R_b, o_b, prior).point_mm
    assert_allclose(found[:2], CENTRE[:2], atol=0.2)  # across the axis: the motion decides
    assert_allclose(found[2], prior[2], atol=1e-6)  # along it: nothing moves, the landmark stays


def test_a_segment_fixed_to_the_trunk_and_noise(rng: np.random.Generator) -> None:
    """The shoulder case: one segment is the (translated) trunk; 0.5 mm of noise moves the centre by under 1 mm."""
    rel = Rotation.from_rotvec(rng.normal(0.0, 0.5, (500, 3))).as_matrix()
    R_a, o_a, R_b, o_b = two_segments(rel, rng, moving_a=False)
    o_b = o_b + rng.normal(0.0, 0.5, o_b.shape)
    found = shared_point(R_a, o_a, R_b, o_b, CENTRE + 30.0)
    assert np.linalg.norm(found.point_mm - CENTRE) < 1.0


def test_frames_with_a_bad_cluster_are_trimmed(rng: np.random.Generator) -> None:
    rel = Rotation.from_rotvec(rng.normal(0.0, 0.6, (300, 3))).as_matrix()
    R_a, o_a, R_b, o_b = two_segments(rel, rng)
    o_b[:15] += rng.normal(0.0, 60.0, (15, 3))  # a marker swapped for a moment: 5 % of frames far off
    R_a[20:25] = np.nan  # and a few frames where one cluster is not tracked
    found = shared_point(R_a, o_a, R_b, o_b, CENTRE + 20.0, ridge=0.0)
    assert found.n_frames <= 300 - 5 - 15 + 2
    assert np.linalg.norm(found.point_mm - CENTRE) < 1.0
    untrimmed = shared_point(R_a, o_a, R_b, o_b, CENTRE + 20.0, ridge=0.0, trim=np.inf)
    assert np.linalg.norm(untrimmed.point_mm - CENTRE) > np.linalg.norm(found.point_mm - CENTRE)


def test_without_a_tracked_frame_the_first_guess_stays(rng: np.random.Generator) -> None:
    rel = Rotation.from_rotvec(rng.normal(0.0, 0.6, (10, 3))).as_matrix()
    R_a, o_a, R_b, o_b = two_segments(rel, rng)
    found = shared_point(np.full_like(R_a, np.nan), o_a, R_b, o_b, CENTRE + 5.0)
    assert found.n_frames == 0
    assert_allclose(found.point_mm, CENTRE + 5.0)
