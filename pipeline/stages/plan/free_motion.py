"""Point-to-point free motion in closed form (eq. 13-16, ``M = 1``).

Imposing ``q(0) = q_0`` and ``q(t'_fin) = q_fin`` on eq. (10) with one
component gives, per joint (``o`` the Hadamard product, divisions element-wise):

.. math::

    \\alpha_1 = \\frac{(q_{fin} - q_0) - (S_0(1) - S_0(0))}{S_1(1) - S_1(0)}, \\qquad
    \\bar q = q_0 - S_0(0) - \\alpha_1 \\circ S_1(0).

Eq. (16) as printed reads ``q_bar = q_0 - alpha_1 o S_1(0)``: it drops the
``S_0(0)`` that eq. (13) carries, and then misses ``q_0`` by ``S_0(0)``. We use
the form consistent with eq. (13) (the one above).

**Near-zero denominators.** Where ``|S_1(1) - S_1(0)| < min_delta`` for a
joint (its first component starts and ends at almost the same value), the
division would blow up. That joint falls back, in this order, to

1. the component ``k`` with the largest ``|S_k(1) - S_k(0)|``, if that is at
   least ``min_delta``: the same formula with ``S_k`` (start and goal exact,
   ``|alpha_k| <= |Delta| / min_delta``);
2. otherwise a ridge (Tikhonov) least-squares solve over all components,
   ``alpha = d (d.d + min_delta^2)^-1 Delta`` with ``d_k = S_k(1) - S_k(0)``,
   bounded by ``|Delta| / (2 min_delta)``; start is met exactly through
   ``q_bar``, the goal only approximately, and the joint is flagged inexact.

The result never holds inf or NaN, and names the joints that fell back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class FreeMotion:
    """Closed-form free motion.

    Attributes
    ----------
    q_bar : array, shape (7,)
        Average posture (rad).
    alpha : array, shape (7, K)
        Weights of components ``1..K`` (``K = 1`` unless a joint fell back to a
        higher component).
    component : array of int, shape (7,)
        The component (1-based) each joint uses; 0 for a ridge solve over all.
    fallback : array of bool, shape (7,)
        Joints whose ``S_1(1) - S_1(0)`` was near zero.
    exact : array of bool, shape (7,)
        Joints whose start and goal are met exactly (to rounding).
    """

    q_bar: FloatArray
    alpha: FloatArray
    component: np.ndarray
    fallback: np.ndarray
    exact: np.ndarray

    @property
    def fallback_joints(self) -> list[int]:
        """1-based joint numbers that fell back."""
        return [int(j) + 1 for j in np.flatnonzero(self.fallback)]


def endpoint_values(design_at_ends: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split basis values at u = 0 and u = 1 (shape (7, 1+s, 2)) into two (7, 1+s) arrays."""
    return design_at_ends[:, :, 0], design_at_ends[:, :, 1]


def closed_form(
    q0: FloatArray,
    q_fin: FloatArray,
    e0: FloatArray,
    e1: FloatArray,
    *,
    min_delta: float,
) -> FreeMotion:
    """Solve eq. (13) for ``(q_bar, alpha_1)``, with the fallback of the module docstring.

    Parameters
    ----------
    q0, q_fin : array, shape (7,)
        Start and goal poses (rad).
    e0, e1 : array, shape (7, 1 + s_max)
        Basis values ``S_0..S_smax`` at u = 0 and u = 1.
    min_delta : float
        Threshold below which ``|S_k(1) - S_k(0)|`` counts as zero
        (``plan.min_delta``; components have unit L2 norm, so their endpoint
        differences are of order 1).

    Returns
    -------
    FreeMotion
    """
    q0 = np.asarray(q0, dtype=float)
    q_fin = np.asarray(q_fin, dtype=float)
    d1 = e1[:, 1] - e0[:, 1]
    rhs = (q_fin - q0) - (e1[:, 0] - e0[:, 0])
    ok = np.abs(d1) >= min_delta
    if ok.all():  # the fast path: eq. (15) and eq. (16) as implied by eq. (13)
        a1 = rhs / d1
        q_bar = q0 - e0[:, 0] - a1 * e0[:, 1]
        alpha = a1[:, None]
        return FreeMotion(
            q_bar=q_bar,
            alpha=alpha,
            component=np.ones(N_JOINTS, dtype=int),
            fallback=np.zeros(N_JOINTS, dtype=bool),
            exact=np.ones(N_JOINTS, dtype=bool),
        )
    return _closed_form_fallback(q0, rhs, e0, e1, ok, min_delta)


def _closed_form_fallback(
    q0: FloatArray, rhs: FloatArray, e0: FloatArray, e1: FloatArray, ok: np.ndarray, min_delta: float
) -> FreeMotion:
    s_max = e0.shape[1] - 1
    d = e1[:, 1:] - e0[:, 1:]  # (7, s_max)
    alpha = np.zeros((N_JOINTS, s_max))
    component = np.ones(N_JOINTS, dtype=int)
    exact = np.ones(N_JOINTS, dtype=bool)
    alpha[ok, 0] = rhs[ok] / d[ok, 0]
    for j in np.flatnonzero(~ok):
        k = int(np.argmax(np.abs(d[j])))
        if abs(d[j, k]) >= min_delta:
            alpha[j, k] = rhs[j] / d[j, k]
            component[j] = k + 1
        else:  # ridge least squares: bounded, inexact goal
            alpha[j] = d[j] * rhs[j] / (d[j] @ d[j] + min_delta**2)
            component[j] = 0
            exact[j] = False
    q_bar = q0 - e0[:, 0] - np.einsum("jk,jk->j", alpha, e0[:, 1:])
    used = np.flatnonzero(np.any(alpha != 0, axis=0))
    K = int(used.max()) + 1 if used.size else 1
    return FreeMotion(q_bar=q_bar, alpha=alpha[:, :K], component=component, fallback=~ok, exact=exact)
