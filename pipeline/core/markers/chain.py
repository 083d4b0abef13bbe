"""A subject's marker model as the compiled kernel sees it, and the closed-form pose guess.

:class:`MarkerChain` holds every marker as a point rigidly attached to one
segment (the arrays :attr:`pipeline.core.arm.kernel.Kernel.attached_points`
takes); the EKF filters with it and calibration starts from it.
:func:`pose_from_supports` is the closed-form first guess of the joint angles
from each support's rigid fit, and :func:`support_counts` /
:func:`full_support_frames` say which frames show every support.
Lengths are in mm and angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.arm.geometry import N_JOINTS, as_joint_array
from pipeline.core.arm.kernel import EXACT
from pipeline.core.markers.models import SUPPORTS, MarkerModel
from pipeline.core.markers.rigid import kabsch_frames
from pipeline.core.vocabulary.compiled import cached_njit
from pipeline.core.vocabulary.types import BoolArray, FloatArray, IntArray


@dataclass(frozen=True)
class MarkerChain:
    """The marker model of one subject as the arrays the compiled kernel needs.

    Every marker is rigidly attached to one segment; ``local_mm`` is its
    position in that segment's frame relative to the segment's proximal joint
    centre (shoulder, elbow or wrist).

    Attributes
    ----------
    segment : array of int, shape (m,)
        Segment of each marker: 0 upper arm, 1 forearm, 2 hand.
    local_mm : array, shape (m, 3)
    l_ua_mm, l_fa_mm : float
        Bone lengths.
    shoulder_mm : array, shape (3,)
        Shoulder centre in the chest-plate frame.
    """

    segment: IntArray
    local_mm: FloatArray
    l_ua_mm: float
    l_fa_mm: float
    shoulder_mm: FloatArray

    @classmethod
    def from_model(cls, model: MarkerModel, params: FloatArray) -> MarkerChain:
        """Read the segment-local marker positions off the model at the zero pose.

        At ``q = 0`` every segment frame is the identity, so a marker's local
        position is its predicted position minus its segment's proximal joint.
        This works for any marker model whose markers are rigid on the chain's
        segments and which names each support's markers in ``support_slices``.
        """
        params = np.asarray(params, dtype=float)
        geometry = model.geometry(params)
        at_zero = model.predict(np.zeros((1, N_JOINTS)), params)[0]
        segment = np.empty(model.n_markers, dtype=np.int64)
        for g, support in enumerate(SUPPORTS):
            segment[model.support_slices[support]] = g
        shoulder = np.asarray(geometry.shoulder_mm, dtype=float)
        origins = np.stack([
            shoulder,
            shoulder + [0.0, geometry.l_ua_mm, 0.0],
            shoulder + [0.0, geometry.l_ua_mm + geometry.l_fa_mm, 0.0],
        ])
        return cls(
            segment=segment,
            local_mm=at_zero - origins[segment],
            l_ua_mm=float(geometry.l_ua_mm),
            l_fa_mm=float(geometry.l_fa_mm),
            shoulder_mm=shoulder,
        )

    @property
    def n_markers(self) -> int:
        """Markers on the chain (``m``)."""
        return len(self.segment)

    def predict(self, q_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Markers and their Jacobian with the EKF's kernel (:data:`~pipeline.core.arm.kernel.EXACT`).

        Parameters
        ----------
        q_rad : array, shape (n, 7)

        Returns
        -------
        markers_mm : array, shape (n, m, 3)
        jacobian : array, shape (n, m, 3, 7), mm/rad
        """
        q = as_joint_array(q_rad)
        pos = np.empty((len(q), self.n_markers, 3))
        jac = np.zeros((len(q), self.n_markers, 3, N_JOINTS))
        EXACT.attached_points_batch(q, self.segment, self.local_mm, self.l_ua_mm, self.l_fa_mm, self.shoulder_mm,
                                   pos, jac)
        return pos, jac


def _euler_from_supports(R_seg: FloatArray) -> FloatArray:
    """Joint angles from the three segment rotations, shape (n, 3, 3, 3) -> (n, 7).

    ``R_ua = Ry(q1) Rz(q2) Rx(q3)``, ``R_ua^T R_fa = Rz(q4) Ry(q5)``,
    ``R_fa^T R_h = Rx(q6) Rz(q7)`` (ARM_MODEL.md); the two-angle factors are
    read off by least squares on the matrix entries (``atan2`` of pairs), so a
    noisy rotation still gives the nearest angles.
    """
    R_ua, R_fa, R_h = R_seg[:, 0], R_seg[:, 1], R_seg[:, 2]
    q = np.empty((len(R_seg), 7))
    q[:, 1] = np.arctan2(R_ua[:, 1, 0], np.hypot(R_ua[:, 0, 0], R_ua[:, 2, 0]))
    q[:, 0] = np.arctan2(-R_ua[:, 2, 0], R_ua[:, 0, 0])
    q[:, 2] = np.arctan2(-R_ua[:, 1, 2], R_ua[:, 1, 1])
    M = np.einsum("nji,njk->nik", R_ua, R_fa)  # Rz(q4) Ry(q5)
    q[:, 3] = np.arctan2(-M[:, 0, 1], M[:, 1, 1])
    q[:, 4] = np.arctan2(-M[:, 2, 0], M[:, 2, 2])
    M = np.einsum("nji,njk->nik", R_fa, R_h)  # Rx(q6) Rz(q7)
    q[:, 6] = np.arctan2(-M[:, 0, 1], M[:, 0, 0])
    q[:, 5] = np.arctan2(-M[:, 1, 2], M[:, 2, 2])
    return q


def _minimal_turn(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotations taking unit vectors ``a`` onto ``b``, shape (n, 3) each -> (n, 3, 3) (Rodrigues)."""
    v = np.cross(a, b)
    c = np.einsum("ni,ni->n", a, b)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K = K - np.transpose(K, (0, 2, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(c > -1.0 + 1e-9, 1.0 / (1.0 + c), 0.0)
    turn: FloatArray = np.eye(3) + K + np.einsum("nij,njk->nik", K, K) * scale[:, None, None]
    return turn


def _sparse_support_rotation(markers_mm: FloatArray, local_mm: FloatArray, joint_mm: FloatArray,
                             parent_R: FloatArray) -> FloatArray:
    """A segment's rotation from a support of one or two markers and its proximal joint centre, (n, 3, 3).

    With the joint centre (local origin) the markers give three points or
    more where two markers are seen: a rigid fit of those. With one marker,
    the joint-to-marker direction fixes two of the three rotation angles: the
    parent segment's frame turned by the least rotation that points the
    marker's local direction at it. Frames with no marker seen keep the
    parent's frame.
    """
    points = np.concatenate([joint_mm[:, None, :], markers_mm], axis=1)
    layout = np.concatenate([np.zeros((1, 3)), local_mm], axis=0)
    R = np.array(parent_R, dtype=float, copy=True)
    seen = np.all(np.isfinite(markers_mm), axis=-1)  # (n, k)
    n_seen = seen.sum(axis=1)
    many = n_seen >= 2
    if many.any():
        R[many], _ = kabsch_frames(points[many], layout)
    one = n_seen == 1
    if one.any():
        rows = np.flatnonzero(one)
        col = np.argmax(seen[rows], axis=1)
        world = markers_mm[rows, col] - joint_mm[rows]
        local = np.einsum("nij,nj->ni", parent_R[rows], local_mm[col])
        unit = np.linalg.norm(world, axis=1) > 1e-6
        turn = _minimal_turn(local / np.linalg.norm(local, axis=1, keepdims=True),
                             world / np.maximum(np.linalg.norm(world, axis=1, keepdims=True), 1e-12))
        R[rows[unit]] = np.einsum("nij,njk->nik", turn[unit], parent_R[rows[unit]])
    return R


def pose_from_supports(markers_mm: FloatArray, chain: MarkerChain, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """Closed-form first guess of q from each support's rigid fit (Kabsch).

    Each support alone fixes its segment's rotation; the joint angles follow
    from the relative rotations. A segment whose support has fewer than three
    visible markers takes its joints' mid-range values. A support of only one
    or two markers in the model (Plug-in Gait's hand, an ISB forearm of two
    styloids) is fitted together with its proximal joint centre, placed by the
    segments before it (:func:`_sparse_support_rotation`). Angles are wrapped
    by 2 pi into the joint limits where possible, then clipped.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        Chest-frame markers, NaN where missing.
    chain : MarkerChain
    lower, upper : array, shape (7,)

    Returns
    -------
    q_rad : array, shape (n, 7)
    """
    n = len(markers_mm)
    R_seg = np.empty((n, 3, 3, 3))
    joint = np.broadcast_to(np.asarray(chain.shoulder_mm, dtype=float), (n, 3))
    parent = np.broadcast_to(np.eye(3), (n, 3, 3))
    for g in range(3):
        idx = np.flatnonzero(chain.segment == g)
        if len(idx) >= 3:
            R, _ = kabsch_frames(markers_mm[:, idx], chain.local_mm[idx])
        else:
            # A parent frame that is unknown (NaN) leaves this one unknown: its joints take the mid-range values.
            R = _sparse_support_rotation(markers_mm[:, idx], chain.local_mm[idx], joint, parent)
        R_seg[:, g] = R
        if g < 2:
            length = chain.l_ua_mm if g == 0 else chain.l_fa_mm
            joint = joint + R[:, :, 1] * length  # the next segment's proximal joint: elbow, then wrist
            parent = R
    with np.errstate(invalid="ignore"):
        q = _euler_from_supports(R_seg)
    mid = 0.5 * (lower + upper)
    q = np.where(np.isfinite(q), q, mid)
    for shift in (2 * np.pi, -2 * np.pi):
        moved = q + shift
        q = np.where((q < lower) | (q > upper), np.where((moved >= lower) & (moved <= upper), moved, q), q)
    return np.clip(q, lower, upper)


@cached_njit
def _support_counts(y: FloatArray, seg: IntArray, out: IntArray) -> None:  # pragma: no cover - compiled
    """out[k, g] = visible markers of support g in frame k."""
    for k in range(y.shape[0]):
        for g in range(3):
            out[k, g] = 0
        for mk in range(y.shape[1]):
            if np.isfinite(y[k, mk, 0]) and np.isfinite(y[k, mk, 1]) and np.isfinite(y[k, mk, 2]):
                out[k, seg[mk]] += 1


def support_counts(markers_mm: FloatArray, chain: MarkerChain) -> IntArray:
    """Visible markers of each support per frame, shape (n, 3) int."""
    out = np.empty((len(markers_mm), 3), dtype=np.int64)
    _support_counts(np.ascontiguousarray(markers_mm, dtype=float), chain.segment, out)
    return out


def full_support_frames(markers_mm: FloatArray, chain: MarkerChain, min_per_support: int = 3) -> BoolArray:
    """Frames where every support has at least ``min_per_support`` visible markers, shape (n,) bool.

    A support with fewer markers in the model (a Plug-in Gait hand) needs all of them.
    """
    sizes = np.bincount(chain.segment, minlength=3)
    full: BoolArray = np.all(support_counts(markers_mm, chain) >= np.minimum(min_per_support, sizes), axis=1)
    return full
