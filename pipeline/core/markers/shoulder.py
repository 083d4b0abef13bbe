"""A moving shoulder: the chain's base follows the arm-side acromion (a cluster or one marker) frame by frame.

The paper's chain hangs from a shoulder centre fixed in the trunk frame (``t``,
three of the 14 parameters). On recorded data with acromion markers the
shoulder girdle visibly moves: the arm-side acromion cluster's centre moves
away from its static-trial position in the trunk frame, by different amounts
from trial to trial and within a trial. A centre fixed to the trunk cannot
follow that. With this option the centre keeps a constant offset from the
cluster:

.. math::

    s_k = t + b_k, \\qquad b_k = c_k - c_s, \\qquad
    f_k(q_k, p_G) = f(q_k, p_G) + b_k,

where ``c_k`` is the cluster's centre in frame ``k`` (from the rigid fit of its
markers to their static layout, so one hidden marker does not shift it) and
``c_s`` its centre in the static trial, both in the trunk frame. ``t`` is the
centre at the static pose, so it keeps its meaning and its first estimate, and
``t - c_s`` is the offset of the joint centre from the cluster that calibration
estimates. The base of the chain is translated by ``b_k``; its orientation stays
the trunk's, so the seven joint angles keep the paper's meaning (the humerus
relative to the trunk). ``b_k`` is measured, not estimated: it does not depend
on ``q`` or ``p_G``, so calibration (eq. 1-2) keeps its Jacobian and the EKF
takes ``b_k`` as a known input of its measurement model
(``y_k = f(q_k) + b_k + v_k``, eq. 3).

Why a translation and not the cluster's full rigid motion (``s_k = R_k t +
o_k``): on the UE-ADL trials, the point about which the upper-arm cluster
turns stays closer to a point that translates with the acromion cluster than
to one that also turns with it, or to one fixed in the trunk. The acromion
cluster's rotation is mostly skin sliding over the acromion, and applying it
moves the centre more than it helps.

One acromion marker (the ISB and Plug-in Gait sets: ``trunk.acromion`` of an
``isb_thorax`` trunk) gives the same translation without a fit: ``c_k`` is the
marker itself in the trunk frame and ``c_s`` its static-trial position, so
``b_k = a_k - a_s`` is the acromion's displacement relative to the thorax. The
model assumes that the gleno-humeral centre translates with the acromion as
the shoulder girdle elevates, protracts or retracts, and that the girdle's
rotation (which, with the scapula's upward rotation during arm elevation,
moves the acromion relative to the humeral head) stays small beside that
translation; the part it does not cover goes into the residuals as it does
with a fixed shoulder. Gaps of the marker are bridged as a cluster's are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.markers.rigid import bridge_pose_gaps, fast_kabsch_frames
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class ShoulderCluster:
    """The markers the shoulder centre follows and their static layout.

    Attributes
    ----------
    names : tuple of str
        The arm-side acromion cluster's markers (at least three), or one acromion marker.
    layout_mm : array, shape (k, 3)
        Their positions in the trunk frame in the static trial.
    """

    names: tuple[str, ...]
    layout_mm: FloatArray


@dataclass(frozen=True)
class BaseMotion:
    """Per-frame translation of the chain's base (trunk frame).

    Attributes
    ----------
    offset_mm : array, shape (n, 3)
        ``b_k = c_k - c_s``: the shoulder cluster's centre relative to its static position.
        Zero where ``ok`` is False.
    ok : array of bool, shape (n,)
        The frame has a cluster pose (fitted, or bridged across a short gap);
        a frame without one has no base for the chain, and the caller leaves
        its arm markers out.
    bridged : array of bool, shape (n,)
        Its pose was interpolated across a gap of the cluster's markers.
    """

    offset_mm: FloatArray
    ok: np.ndarray
    bridged: np.ndarray

    def __len__(self) -> int:
        return len(self.ok)

    @classmethod
    def concatenate(cls, parts: list[BaseMotion]) -> BaseMotion:
        """Trials end to end."""
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in ("offset_mm", "ok", "bridged")))


def track_cluster(cluster_trunk_mm: FloatArray, cluster: ShoulderCluster, max_gap_frames: int) -> BaseMotion:
    """The cluster centre's displacement from its static position, frame by frame (one trial).

    Parameters
    ----------
    cluster_trunk_mm : array, shape (n, k, 3)
        The cluster's markers (or the one acromion marker, k = 1) in the trunk frame, NaN where missing.
    cluster : ShoulderCluster
    max_gap_frames : int
        Runs of frames with fewer than three cluster markers up to this long
        get a pose interpolated between their neighbours (slerp; held at the
        trial's ends), as the trunk frame's gaps are (``chest.max_gap_frames``).

    Returns
    -------
    BaseMotion
    """
    if len(cluster.names) == 1:
        # One marker: its displacement is the translation (no rotation to fit); identity rotations where it is
        # seen let the cluster's gap bridging fill its gaps.
        seen = np.all(np.isfinite(cluster_trunk_mm[:, 0]), axis=1)
        R = np.where(seen[:, None, None], np.eye(3), np.nan)
        o = cluster_trunk_mm[:, 0] - cluster.layout_mm[0]
    else:
        R, o = fast_kabsch_frames(cluster_trunk_mm, cluster.layout_mm)
    R, o, bridged = bridge_pose_gaps(R, o, int(max_gap_frames))
    centre_static = cluster.layout_mm.mean(axis=0)
    offset = np.einsum("nij,j->ni", R, centre_static) + o - centre_static
    ok = np.all(np.isfinite(offset), axis=1)
    return BaseMotion(offset_mm=np.where(ok[:, None], offset, 0.0), ok=ok, bridged=bridged & ok)


def markers_for_chain(markers_mm: FloatArray, motion: BaseMotion | None) -> FloatArray:
    """The markers the fixed-base chain explains: ``y_k - b_k``, shape (n, m, 3) (``markers_mm`` if no motion).

    With a known base translation the measurement model ``y_k = f(q_k) + b_k + v_k``
    has the same residuals and Jacobians as ``y_k - b_k = f(q_k) + v_k``, so
    calibration and the EKF keep their fixed-base model and take these markers.
    """
    if motion is None:
        return markers_mm
    return markers_mm - motion.offset_mm[:, None, :]
