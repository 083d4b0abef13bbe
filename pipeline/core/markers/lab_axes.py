"""A lab's axes and the project's frame; a subject's still posture: its trunk's long axis and its stillest window.

Recordings arrive in the lab's (camera) frame, whose up axis is whatever the
lab set up: z for many Vicon and Phase Space labs, y for OpenSim, Qualisys
and many others. The project's frame (``ARM_MODEL.md``) has z up, y
forward and x to the right. A marker-set file's ``lab`` block
(:mod:`pipeline.core.markers.markerset`) names the lab's ``up`` axis and,
optionally, its ``forward`` axis, each one of :data:`AXES`; the importer turns
every recording into the project's frame with :func:`lab_rotation`, a proper
rotation (a signed permutation of the axes with determinant +1), so the
coordinates are moved, never rounded.

Only ``up`` changes a joint angle: the arm is expressed in the trunk's frame,
which the trunk markers give (a plate's layout, or the acromions' line
about the vertical), so the lab's heading falls out. ``forward`` only fixes
which way the stored lab frame's y points; without it
:func:`default_forward` picks one.

Because a wrong ``up`` gives plausible numbers and wrong angles, the import
checks it against each subject's still posture: the trunk's long axis
(:func:`plate_long_axis`, :func:`sternum_acromions_long_axis`) must point
within a tolerance of the declared up (:func:`tilt_deg`);
:func:`nearest_axis` names the lab axis the data suggests instead.

Without a static trial the posture is the stillest window of a subject's
trials (:func:`stillest_window`): the window of given length whose fastest
marker is slowest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from pipeline.core.markers.rigid import kabsch_frames
from pipeline.core.vocabulary.types import FloatArray

#: The axis names a ``lab`` block takes: a sign and a lab axis.
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: The project's up axis, and the lab's when a marker-set file does not say.
DEFAULT_UP = "+z"
#: Marker speeds of a window are measured over this span (s): long enough that camera noise of a few
#: tenths of a mm stays a few mm/s, short enough that a movement within the window shows.
SPEED_SPAN_S = 0.1


def axis_vector(name: str) -> FloatArray:
    """The unit vector (3,) of an axis name of :data:`AXES` (``"-y"`` is (0, -1, 0))."""
    if name not in AXES:
        raise ValueError(f"axis {name!r} is not one of {', '.join(AXES)}")
    v = np.zeros(3)
    v["xyz".index(name[1])] = 1.0 if name[0] == "+" else -1.0
    return v


def default_forward(up: str) -> str:
    """The forward axis taken when a lab names only ``up``: the axis before up's, x -> z -> y -> x, positive.

    For ``+z`` it is ``+y`` (the project's own frame, the identity); for ``+y`` it is ``+x``, OpenSim's
    forward (its right is then ``+z``).
    """
    axis_vector(up)  # raises on a name outside AXES
    return "+" + "zxy"["xyz".index(up[1])]


def lab_rotation(up: str, forward: str | None = None) -> FloatArray:
    """The rotation ``R`` (3, 3) from the lab's frame to the project's: ``p_project = R @ p_lab``.

    Its rows are the project's x (right = forward x up), y (forward) and z (up) in lab coordinates,
    so ``det R = +1``. ``forward`` defaults to :func:`default_forward`.

    Raises
    ------
    ValueError
        If an axis is not one of :data:`AXES`, or ``forward`` is parallel to ``up``.
    """
    u = axis_vector(up)
    f = axis_vector(forward if forward is not None else default_forward(up))
    if abs(float(f @ u)) > 0.5:
        raise ValueError(f"forward {forward!r} is parallel to up {up!r}: it must be one of the other four axes")
    return np.vstack([np.cross(f, u), f, u])


def to_project_frame(markers_mm: FloatArray, rotation: FloatArray) -> FloatArray:
    """Markers (..., 3) in the lab frame turned into the project's frame by a :func:`lab_rotation`.

    The rotation is a signed permutation, applied as one: each output coordinate is a lab coordinate
    or its negation, bit for bit (a matrix product would add zeros, and turn an infinite coordinate
    into NaN). The identity returns ``markers_mm`` itself.
    """
    if np.array_equal(rotation, np.eye(3)):
        return markers_mm
    columns = np.abs(rotation).argmax(axis=1)
    signs = rotation[np.arange(3), columns]
    turned: FloatArray = markers_mm[..., columns] * signs.astype(markers_mm.dtype)
    return turned


def nearest_axis(v: FloatArray) -> str:
    """The name (:data:`AXES`) of the lab axis closest to the direction ``v`` (3,)."""
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] >= 0 else "-") + "xyz"[i]


def tilt_deg(long_axis: FloatArray, up: str) -> float:
    """Angle (deg) between a trunk's long axis (3,) and the lab axis ``up``."""
    u = np.asarray(long_axis, dtype=float)
    cos = float(u @ axis_vector(up)) / float(np.linalg.norm(u))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def plate_long_axis(points_mm: FloatArray, layout_mm: FloatArray) -> FloatArray:
    """The up axis (3,) of a rigid plate whose markers ``points_mm`` (m, 3) are at ``layout_mm`` (m, 3, plate frame).

    The plate's layout is given in the base frame (x right, y forward, z up), so its fitted frame's
    z column is the trunk's long axis in the frame of ``points_mm``.
    """
    R, _ = kabsch_frames(np.asarray(points_mm, dtype=float)[None], np.asarray(layout_mm, dtype=float))
    return np.asarray(R[0][:, 2])


def sternum_acromions_long_axis(sternum_mm: FloatArray, left_mm: FloatArray, right_mm: FloatArray) -> FloatArray:
    """The trunk's long axis (3,) from a sternum marker (3,) and the left and right acromion markers (k, 3) each.

    The normal of the plane that fits the sternum and every acromion marker best (least squares), on
    the side that makes (right - left, sternum - acromions' midpoint, normal) right-handed: the sternum
    lies in front of the acromions, so that side is up. The acromion markers lie about level across
    the shoulders and the sternum marker, on the upper sternum, a few cm below them, so the normal
    stays within some degrees of the trunk's axis; with one marker per acromion it is the normal of
    the triangle, which leans forward by the angle from the acromions down to the sternum marker.
    """
    sternum = np.asarray(sternum_mm, dtype=float)
    left, right = np.asarray(left_mm, dtype=float), np.asarray(right_mm, dtype=float)
    side = np.cross(right.mean(axis=0) - left.mean(axis=0), sternum - 0.5 * (left.mean(axis=0) + right.mean(axis=0)))
    points = np.vstack([sternum[None], left, right])
    normal: FloatArray = np.linalg.svd(points - points.mean(axis=0))[2][-1]
    return normal if float(normal @ side) >= 0 else -normal


@dataclass(frozen=True)
class StillWindow:
    """The stillest window of a trial: ``n_frames`` from ``first_frame``, its fastest marker at ``max_speed_mm_s``."""

    first_frame: int
    n_frames: int
    max_speed_mm_s: float


def stillest_window(markers_mm: FloatArray, rate_hz: float, n_frames: int) -> StillWindow | None:
    """The window of ``n_frames`` consecutive frames in which the fastest marker is slowest.

    A marker's speed at frame ``i`` is ``|p[i + h] - p[i]| / (h / rate_hz)`` with ``h`` the frames of
    :data:`SPEED_SPAN_S` (at least 1); a window's motion is the largest such speed, over its markers and
    the spans inside it. Only windows in which every marker is visible in every frame count.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        The markers a still posture needs, NaN where occluded.
    rate_hz : float
    n_frames : int
        Window length in frames (> the span).

    Returns
    -------
    StillWindow or None
        The earliest of the stillest windows, or None if the trial has no window of visible markers.
    """
    n = markers_mm.shape[0]
    h = max(1, int(round(SPEED_SPAN_S * rate_hz)))
    if n_frames <= h:
        raise ValueError(f"a still window of {n_frames} frames is not longer than the speed span of {h} frames")
    if n < n_frames:
        return None
    step = np.linalg.norm(markers_mm[h:] - markers_mm[:-h], axis=-1)  # (n - h, m)
    speed = np.where(np.isnan(step), np.inf, step).max(axis=1) * (rate_hz / h)  # (n - h,), inf: an occlusion
    spans = n_frames - h  # the spans inside a window: speed[a], ..., speed[a + spans - 1]
    # maximum_filter1d centres its window: entry c covers speed[c - spans // 2 : c - spans // 2 + spans].
    worst = maximum_filter1d(speed, size=spans, mode="nearest")[spans // 2: spans // 2 + n - n_frames + 1]
    first = int(np.argmin(worst))
    if not np.isfinite(worst[first]):
        return None
    return StillWindow(first_frame=first, n_frames=n_frames, max_speed_mm_s=float(worst[first]))
