"""Spherical obstacles: arm-to-obstacle distances and the potential of eq. (18-19).

The arm is three segments, shoulder-elbow, elbow-wrist and wrist-hand centre
(:data:`pipeline.core.arm.geometry.POINT_NAMES`). The distance from an obstacle centre
``c`` to a segment ``[a, b]`` is ``|c - (a + u (b - a))|`` with
``u = clip((c - a).(b - a) / |b - a|^2, 0, 1)``; ``m_i`` (eq. 18) is its
minimum over the three segments and the whole trajectory (its samples).

Potential forms (``plan.potential``):

* ``literal``: eq. (19) as printed, ``P_i = 1 / max(m_i, R_i)^2``. Inside a
  sphere it is flat (``1/R^2``) and has no gradient, so a trajectory that
  starts through an obstacle, which is what the paper's protocol does,
  never moves out.
* ``penetration`` (default): ``1 / m_i^2`` outside (the same as eq. 19 there)
  and, for ``m_i < R_i``, its C1 linear continuation plus a quadratic
  penetration penalty,
  ``1/R^2 + 2 (R - m)/R^3 + kappa ((R - m)/R)^2 / R^2``: it keeps growing,
  with a gradient, the deeper the arm goes, so the optimiser is pushed out
  of a penetrated sphere. Units: 1/mm^2, like eq. (18).

The hard minimum over samples and segments is not differentiable where the
closest sample switches; with ``softmin_mm = tau > 0`` the planner uses the
smooth minimum ``-tau log sum exp(-d / tau)`` (never above the true minimum,
so it errs on the safe side), with ``tau = 0`` the hard minimum and its
(sub)gradient. Gradients are analytic: ``d d / d q = n . ((1 - u) J_a + u J_b)``
(envelope theorem on the closest point, ``n`` the unit vector from the
centre to it, ``J`` the point Jacobians, :func:`pipeline.core.arm.chain.points_and_jacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.config.plan import PlanConfig, Potential
from pipeline.core.arm.chain import points_and_jacobian
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.vocabulary.types import FloatArray

#: Segments as (start point, end point) indices into ArmPose.points_mm.
SEGMENTS = ((0, 1), (1, 2), (2, 3))
SEGMENT_NAMES = ("upper_arm", "forearm", "hand")


@dataclass(frozen=True)
class SegmentDistances:
    """Centre-to-segment distances of a sampled trajectory.

    Attributes
    ----------
    distance_mm : array, shape (N, m, 3)
        Obstacle x sample x segment.
    u : array, shape (N, m, 3)
        Position of the closest point along each segment (0 at its start).
    normal : array, shape (N, m, 3, 3)
        Unit vector from the obstacle centre to the closest point.
    """

    distance_mm: FloatArray
    u: FloatArray
    normal: FloatArray

    def minimum(self) -> FloatArray:
        """``m_i`` per obstacle, shape (N,), mm."""
        return self.distance_mm.reshape(self.distance_mm.shape[0], -1).min(axis=1)


def segment_distances(points_mm: FloatArray, centres_mm: FloatArray) -> SegmentDistances:
    """Distances from obstacle centres to the three arm segments at every sample.

    Parameters
    ----------
    points_mm : array, shape (m, 4, 3)
        Shoulder, elbow, wrist, hand-centre positions along the trajectory.
    centres_mm : array, shape (N, 3)
    """
    a = points_mm[:, :3]  # (m, 3 segments, 3)
    ab = points_mm[:, 1:] - a
    c = np.asarray(centres_mm, dtype=float)[:, None, None, :]  # (N, 1, 1, 3)
    ac = c - a[None]
    len2 = np.maximum(np.einsum("msk,msk->ms", ab, ab), 1e-12)
    u = np.clip(np.einsum("nmsk,msk->nms", ac, ab) / len2, 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    diff = closest - c
    dist = np.sqrt(np.einsum("nmsk,nmsk->nms", diff, diff))
    normal = diff / np.maximum(dist, 1e-12)[..., None]
    return SegmentDistances(distance_mm=dist, u=u, normal=normal)


def arm_points(q_rad: FloatArray, geometry: ArmGeometry) -> FloatArray:
    """Shoulder, elbow, wrist and hand positions, shape (m, 4, 3), mm."""
    return points_and_jacobian(q_rad, geometry)[0]


def min_distances(q_rad: FloatArray, geometry: ArmGeometry, centres_mm: FloatArray) -> FloatArray:
    """True (hard) ``m_i`` of a sampled joint trajectory, shape (N,), mm."""
    centres_mm = np.asarray(centres_mm, dtype=float).reshape(-1, 3)
    if centres_mm.shape[0] == 0:
        return np.zeros(0)
    return segment_distances(arm_points(q_rad, geometry), centres_mm).minimum()


def potential_terms(m_mm: FloatArray, radius_mm: FloatArray, form: str, kappa: float) -> tuple[FloatArray, FloatArray]:
    """Per-obstacle potential ``P_i(m_i)`` and ``dP_i/dm_i`` (1/mm^2, 1/mm^3)."""
    m = np.asarray(m_mm, dtype=float)
    R = np.asarray(radius_mm, dtype=float)
    if form == Potential.literal:
        mc = np.maximum(m, R)
        return 1.0 / mc**2, np.where(m > R, -2.0 / mc**3, 0.0)
    if form != Potential.penetration:
        raise ValueError(f"potential must be one of {[str(p) for p in Potential]}, got {form!r}")
    inside = m < R
    ms = np.where(inside, R, m)
    pen = np.where(inside, (R - m) / R, 0.0)
    value = 1.0 / ms**2 + np.where(inside, 2.0 * pen / R**2 + kappa * pen**2 / R**2, 0.0)
    grad = np.where(inside, -2.0 / R**3 - 2.0 * kappa * pen / R**3, -2.0 / ms**3)
    return value, grad


@dataclass(frozen=True)
class ObstacleField:
    """The obstacles of a scenario and the options of their potential.

    Attributes
    ----------
    centres_mm : array, shape (N, 3)
        Sphere centres in the chest-plate frame.
    radii_mm : array, shape (N,)
    form : Potential
        ``penetration`` or ``literal`` (module docstring; ``plan.potential``).
    kappa : float
        Weight of the quadratic penetration penalty (``penetration`` form;
        ``plan.penetration_weight``).
    softmin_mm : float
        Smooth-minimum temperature ``tau`` (0: hard minimum; ``plan.softmin_mm``).
    """

    centres_mm: FloatArray
    radii_mm: FloatArray
    form: Potential
    kappa: float
    softmin_mm: float

    @classmethod
    def from_config(cls, centres_mm: FloatArray, radii_mm: FloatArray, settings: PlanConfig) -> ObstacleField:
        """Spheres (centres (N, 3), radii (N,), mm) with the potential options of ``settings``."""
        return cls(centres_mm, radii_mm, form=settings.potential, kappa=settings.penetration_weight,
                   softmin_mm=settings.softmin_mm)

    @property
    def n(self) -> int:
        return int(self.radii_mm.shape[0])

    def potential(self, q_rad: FloatArray, geometry: ArmGeometry, *,
                  gradient: bool = True) -> tuple[float, FloatArray | None, FloatArray]:
        """``P(q, P_O)`` of eq. (18) for a sampled trajectory, and its gradient.

        Parameters
        ----------
        q_rad : array, shape (m, 7)
            Joint trajectory at the planner's sample times.
        geometry : ArmGeometry

        Returns
        -------
        P : float
            Potential (1/mm^2).
        dP_dq : array, shape (m, 7), or None
            Gradient with respect to each sample's joint angles (1/(mm^2 rad)).
        m : array, shape (N,)
            The (smooth) minimum distances used (mm).
        """
        m_samples = q_rad.shape[0]
        if self.n == 0:
            return 0.0, (np.zeros_like(q_rad) if gradient else None), np.zeros(0)
        points, J = points_and_jacobian(q_rad, geometry)
        sd = segment_distances(points, self.centres_mm)
        d = sd.distance_mm.reshape(self.n, -1)  # (N, m*3)
        dmin = d.min(axis=1)
        tau = self.softmin_mm
        if tau > 0:
            e = np.exp(-(d - dmin[:, None]) / tau)
            s = e.sum(axis=1)
            m = dmin - tau * np.log(s)
            weights = e / s[:, None]
        else:
            m = dmin
            weights = np.zeros_like(d)
            weights[np.arange(self.n), d.argmin(axis=1)] = 1.0
        value, dphi = potential_terms(m, self.radii_mm, self.form, self.kappa)
        if not gradient:
            return float(value.sum()), None, m
        # dP/dd per (obstacle, sample, segment), then onto each segment's end points.
        coef = (dphi[:, None] * weights).reshape(self.n, m_samples, 3)
        wa = ((coef * (1.0 - sd.u))[..., None] * sd.normal).sum(axis=0)  # (m, 3 seg, 3): on segment starts
        wb = ((coef * sd.u)[..., None] * sd.normal).sum(axis=0)  # on segment ends
        wp = np.zeros((m_samples, 4, 3))
        wp[:, :3] += wa
        wp[:, 1:] += wb
        grad = np.einsum("kpc,kpcj->kj", wp, J)
        return float(value.sum()), grad, m


