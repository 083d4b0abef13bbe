"""A lab's axes and a subject's still posture (pipeline.core.markers.lab_axes)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.core.markers.lab_axes import (
    AXES,
    SPEED_SPAN_S,
    axis_vector,
    default_forward,
    lab_rotation,
    nearest_axis,
    plate_long_axis,
    sternum_acromions_long_axis,
    stillest_window,
    tilt_deg,
    to_project_frame,
)
from pipeline.core.markers.models import CHEST_LAYOUT_MM


@pytest.mark.parametrize(("up", "forward"), [(u, f) for u, f in itertools.product(AXES, [*AXES, None])
                                             if f is None or f[1] != u[1]])
def test_every_declaration_is_a_proper_rotation_onto_the_projects_axes(up: str, forward: str | None) -> None:
    R = lab_rotation(up, forward)
    np.testing.assert_array_equal(R @ R.T, np.eye(3))
    assert round(float(np.linalg.det(R))) == 1
    np.testing.assert_array_equal(R @ axis_vector(up), [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(R @ axis_vector(forward or default_forward(up)), [0.0, 1.0, 0.0])


def test_default_forward_keeps_the_projects_frame_and_opensims() -> None:
    assert default_forward("+z") == "+y" and default_forward("-z") == "+y"
    np.testing.assert_array_equal(lab_rotation("+z"), np.eye(3))
    assert default_forward("+y") == "+x"  # OpenSim: x forward, y up, z right
    np.testing.assert_array_equal(lab_rotation("+y") @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])  # its z is our right


def test_bad_axes_are_refused() -> None:
    with pytest.raises(ValueError, match=r"axis 'y' is not one of \+x, -x"):
        lab_rotation("y")
    with pytest.raises(ValueError, match=r"forward '-y' is parallel to up '\+y'"):
        lab_rotation("+y", "-y")


def test_the_rotation_moves_coordinates_bit_for_bit(rng: np.random.Generator) -> None:
    points = rng.normal(0.0, 500.0, (50, 7, 3)).astype(np.float32)
    points[3, 2] = np.nan
    R = lab_rotation("-x", "+z")
    turned = to_project_frame(points, R)
    assert turned.dtype == np.float32
    np.testing.assert_array_equal(turned, np.einsum("ij,nmj->nmi", R, points.astype(float)))
    np.testing.assert_array_equal(to_project_frame(turned, R.T), points)  # and back, exactly
    assert to_project_frame(points, np.eye(3)) is points


def test_nearest_axis_and_tilt() -> None:
    assert nearest_axis(np.array([0.1, 0.9, -0.3])) == "+y" and nearest_axis(np.array([0.0, 0.2, -1.0])) == "-z"
    assert tilt_deg(np.array([0.0, 1.0, 1.0]), "+z") == pytest.approx(45.0)
    assert tilt_deg(np.array([0.0, 0.0, 5.0]), "-z") == pytest.approx(180.0)


def test_a_plates_long_axis_is_its_layouts_z() -> None:
    R = lab_rotation("+y", "+x").T  # project -> lab
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.2), -np.sin(0.2)], [0.0, np.sin(0.2), np.cos(0.2)]])
    points = (R @ tilt @ CHEST_LAYOUT_MM.T).T + [300.0, 1200.0, -50.0]
    np.testing.assert_allclose(plate_long_axis(points, CHEST_LAYOUT_MM), R @ tilt[:, 2], atol=1e-12)


def test_sternum_acromions_long_axis_points_up_on_the_sternums_side() -> None:
    """Level acromion clusters and a sternum marker below and in front: the plane's normal, up."""
    left = np.array([[-150.0, -20.0, 0.0], [-170.0, 20.0, 0.0], [-130.0, 15.0, 0.0]])
    right = left * [-1.0, 1.0, 1.0]
    sternum = np.array([0.0, 70.0, -40.0])
    axis = sternum_acromions_long_axis(sternum, left, right)
    # One marker per acromion: the triangle's normal, leaning forward by the sternum's drop.
    one = sternum_acromions_long_axis(sternum, left[:1] * [1, 0, 1], right[:1] * [1, 0, 1])
    assert tilt_deg(one, "+z") == pytest.approx(np.degrees(np.arctan2(40.0, 70.0)))
    assert nearest_axis(axis) == "+z" and axis[1] > 0 and tilt_deg(axis, "+z") < tilt_deg(one, "+z") - 5.0
    # Upside down (a lab whose -z is up: turned 180 deg about x): the axis is -z.
    flip = np.array([1.0, -1.0, -1.0])
    assert nearest_axis(sternum_acromions_long_axis(sternum * flip, left * flip, right * flip)) == "-z"


def _brute_force(markers: np.ndarray, rate_hz: float, n: int) -> tuple[int, float]:
    h = max(1, int(round(SPEED_SPAN_S * rate_hz)))
    motion = []
    for a in range(markers.shape[0] - n + 1):
        w = markers[a:a + n]
        speed = np.linalg.norm(w[h:] - w[:-h], axis=-1) * rate_hz / h
        motion.append(np.inf if np.isnan(speed).any() else speed.max())
    return int(np.argmin(motion)), float(np.min(motion))


@pytest.mark.parametrize("n", [12, 37, 100])
def test_the_stillest_window_is_the_one_whose_fastest_marker_is_slowest(rng: np.random.Generator, n: int) -> None:
    t = np.arange(400) / 100.0
    markers = np.stack([np.stack([np.sin(f * t), np.cos(f * t), t], axis=-1) * 50.0 for f in (1.0, 2.0, 0.5)], axis=1)
    markers[150:260] = markers[150]  # a still stretch ...
    markers += rng.normal(0.0, 0.2, markers.shape)  # ... with camera noise
    markers[155:157, 1] = np.nan  # an occlusion inside it
    window = stillest_window(markers, 100.0, n)
    assert window is not None and window.n_frames == n
    first, motion = _brute_force(markers, 100.0, n)
    assert window.first_frame == first and window.max_speed_mm_s == pytest.approx(motion, rel=1e-12)
    assert window.first_frame >= 157 and window.first_frame + n <= 260 + 1 and window.max_speed_mm_s < 20.0


def test_no_window_without_visible_markers() -> None:
    markers = np.zeros((50, 2, 3))
    markers[::20, 0] = np.nan
    assert stillest_window(markers, 100.0, 30) is None  # every 30-frame window holds a gap
    assert stillest_window(markers[:10], 100.0, 30) is None  # shorter than the window
    with pytest.raises(ValueError, match="not longer than the speed span"):
        stillest_window(markers, 100.0, 10)
