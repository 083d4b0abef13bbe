"""Functional joint centres: the point two tracked segments share, from their recorded motion.

Landmark joint centres (the shoulder from the greater tubercle, the elbow
midway between the epicondyles) are only first guesses: on the UE-ADL trials
the elbow that the upper-arm cluster carries and the elbow that the forearm
cluster carries, both placed by the static trial's epicondyles, drift apart
during the movements. A chain whose elbow must explain both clusters then
trades elbow flexion for fit, and its elbow range shrinks. The centre of
rotation the clusters' own motion shows (the symmetrical centre of rotation,
SCoRE: Ehrig et al. 2006, J. Biomech. 39:2798) keeps the two copies much
closer together.

The formulation here works in the coordinates of the static trial (the trunk
frame at the static pose), where both segments' markers have known positions.
Each segment's pose in frame ``k`` relative to the static trial is a rigid fit
``x_k = R_k x_s + o_k``. A joint centre ``p`` (static coordinates) is carried
by both segments, so ``R_a,k p + o_a,k = R_b,k p + o_b,k`` for every frame: a
linear least-squares problem in three unknowns,

.. math::

    \\min_p \\sum_k \\lVert (R_{a,k} - R_{b,k}) p + (o_{a,k} - o_{b,k}) \\rVert^2
      + \\lambda n \\lVert p - p_0 \\rVert^2 .

The ridge term toward the landmark estimate ``p_0`` fixes what the motion
leaves undetermined: the position along a hinge's axis when the joint only
flexes, or everything when a segment barely moves. ``lambda`` is small (the
default 0.001 against ``(R_a - R_b)`` entries of order 0.1-1 once a joint
turns by tens of degrees), so the data decide wherever they can. One trimmed
refit leaves out frames whose mismatch exceeds ``trim`` times the median (a
cluster marker swapped or sliding for a moment).

Written here rather than taken from a library: it is one 3x3 linear solve,
and no dependency of the project estimates functional joint centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class FunctionalCentre:
    """A functional joint centre and how well the motion determines it.

    Attributes
    ----------
    point_mm : array, shape (3,)
        The centre in the static trial's coordinates.
    prior_mm : array, shape (3,)
        The landmark estimate it started from.
    mismatch_prior_mm, mismatch_mm : float
        Median distance between the two segments' copies of the prior and of the
        functional centre over the frames used.
    n_frames : int
        Frames used (both segments tracked, within the trim).
    """

    point_mm: FloatArray
    prior_mm: FloatArray
    mismatch_prior_mm: float
    mismatch_mm: float
    n_frames: int

    @property
    def shift_mm(self) -> float:
        """Distance from the landmark estimate."""
        return float(np.linalg.norm(self.point_mm - self.prior_mm))


def _mismatch(A: FloatArray, r: FloatArray, p: FloatArray) -> FloatArray:
    """Per frame, the distance between the two segments' copies of ``p``: ``|A_k p - r_k|``, shape (n,) mm."""
    distance: FloatArray = np.linalg.norm(A @ p - r, axis=1)
    return distance


def shared_point(R_a: FloatArray, o_a_mm: FloatArray, R_b: FloatArray, o_b_mm: FloatArray, prior_mm: FloatArray,
                 *, ridge: float = 1e-3, trim: float = 3.0) -> FunctionalCentre:
    """The point two segments carry together (module docstring).

    Parameters
    ----------
    R_a, R_b : array, shape (n, 3, 3)
        Each segment's rotation relative to the static trial, frame by frame (NaN: not tracked).
    o_a_mm, o_b_mm : array, shape (n, 3)
        Their translations (``x_k = R_k x_s + o_k``), mm.
    prior_mm : array, shape (3,)
        The landmark estimate, static coordinates.
    ridge : float
        ``lambda``: weight of the pull toward ``prior_mm`` per frame.
    trim : float
        Frames whose mismatch exceeds this many medians are left out of the refit.

    Returns
    -------
    FunctionalCentre
        ``point_mm`` is ``prior_mm`` when no frame tracks both segments.
    """
    prior = np.asarray(prior_mm, dtype=float)
    A = R_a - R_b
    r = o_b_mm - o_a_mm
    ok = np.isfinite(A).all(axis=(1, 2)) & np.isfinite(r).all(axis=1)
    A, r = A[ok], r[ok]
    if len(A) == 0:
        return FunctionalCentre(prior, prior, float("nan"), float("nan"), 0)
    mismatch_prior = float(np.median(_mismatch(A, r, prior)))

    def solve(A: FloatArray, r: FloatArray) -> FloatArray:
        n = len(A)
        normal = np.einsum("kji,kjl->il", A, A) + ridge * n * np.eye(3)
        rhs = np.einsum("kji,kj->i", A, r) + ridge * n * prior
        return np.linalg.solve(normal, rhs)

    p = solve(A, r)
    d = _mismatch(A, r, p)
    keep = d <= trim * np.median(d)
    if 0 < keep.sum() < len(d):
        A, r = A[keep], r[keep]
        p = solve(A, r)
    return FunctionalCentre(p, prior, mismatch_prior, float(np.median(_mismatch(A, r, p))), len(A))
