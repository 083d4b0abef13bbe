"""The trajectory model of eq. (10): joint motions spanned by the fPCA basis.

.. math::

    q(t) = \\bar q + S_0(u) + \\sum_{i=1}^{M} \\alpha_i \\circ S_i(u),
    \\qquad u = t / t'_{fin} \\in [0, 1]

The paper writes the linear time warping as ``t'(t) = t'/t'_fin t``; what is
meant (and what we implement) is that the basis, defined on normalised time
``u`` in [0, 1], is stretched onto a motion of any duration ``t'_fin``, so
time derivatives pick up a factor ``t'_fin^-k``:
``d^k q / dt^k = t'_fin^-k d^k S / du^k``.

The basis arrives sampled on a grid (``FunctionalBasis.t_norm``). To evaluate
it at any time we interpolate each basis function with a **quintic
interpolating B-spline** (:func:`scipy.interpolate.make_interp_spline`,
``k=5``): it reproduces the grid values exactly, is C4, so speed,
acceleration and jerk (third derivative) are continuous; a cubic spline would
make the jerk piecewise constant and the jerk metrics grid-dependent. The
fPCA basis is smooth (the fPCA stage smooths it), so a quintic interpolant
does not ring.

**Basis window (beyond the paper).** A basis learned from whole daily-living
trials that start and end at rest (this project's synthetic tasks: reach,
act, return) has ``S_i(1) ~ S_i(0)`` for every component: it cannot express a
net displacement, and eq. (15) divides by ~0. The interpolant can map the
motion onto a window ``[a, b]`` of the basis time instead
(``u_basis = a + (b - a) u``; derivatives pick up ``(b - a)^k``), e.g. the
reach phase ``[0, b]`` of rest-to-rest trials; :func:`auto_window_end`
chooses ``b``. The full window ``[0, 1]`` is the paper's model.

Weights are stored as ``alpha`` of shape (7, M): column ``i - 1`` is the
vector ``alpha_i``. Everything is linear in ``(q_bar, alpha)``, so the
planner precomputes "design" arrays of the basis at its sample times once and
evaluates trajectories with one ``einsum``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from ..core.arm import N_JOINTS, FloatArray
from ..core.basis import FunctionalBasis
from ..core.errors import DataError

#: Degree of the interpolant of the grid basis (see the module docstring).
SPLINE_DEGREE = 5


@dataclass(frozen=True)
class BasisInterpolant:
    """Smooth interpolant of ``S_0, S_1, ..., S_smax`` on normalised time.

    Attributes
    ----------
    basis : FunctionalBasis
        The grid basis it interpolates.
    spline : scipy.interpolate.BSpline
        Vector-valued quintic spline; its values have shape (7 * (1 + s_max),).
    """

    basis: FunctionalBasis
    spline: BSpline = field(repr=False)
    window: tuple[float, float] = (0.0, 1.0)

    @classmethod
    def from_basis(cls, basis: FunctionalBasis, window: tuple[float, float] = (0.0, 1.0)) -> "BasisInterpolant":
        t = np.asarray(basis.t_norm, dtype=float)
        if t.size < SPLINE_DEGREE + 1:
            raise DataError(f"basis grid has {t.size} samples; at least {SPLINE_DEGREE + 1} are needed")
        if np.any(np.diff(t) <= 0):
            raise DataError("basis t_norm is not strictly increasing")
        if abs(t[0]) > 1e-9 or abs(t[-1] - 1.0) > 1e-9:
            raise DataError(f"basis t_norm must span [0, 1], got [{t[0]:g}, {t[-1]:g}]")
        values = np.concatenate([basis.mean_rad[:, None, :], basis.components], axis=1)  # (7, 1+s, n)
        spline = make_interp_spline(t, values.reshape(-1, t.size).T, k=SPLINE_DEGREE)
        a, b = float(window[0]), float(window[1])
        if not (0.0 <= a < b <= 1.0):
            raise ValueError(f"basis window must satisfy 0 <= start < end <= 1, got {window}")
        return cls(basis=basis, spline=spline, window=(a, b))

    def windowed(self, window: tuple[float, float]) -> "BasisInterpolant":
        """The same basis with the motion mapped onto ``[window[0], window[1]]`` of its time."""
        a, b = float(window[0]), float(window[1])
        if not (0.0 <= a < b <= 1.0):
            raise ValueError(f"basis window must satisfy 0 <= start < end <= 1, got {window}")
        return BasisInterpolant(basis=self.basis, spline=self.spline, window=(a, b))

    @property
    def n_components(self) -> int:
        return self.basis.n_components

    def evaluate(self, u: FloatArray, derivative: int = 0) -> FloatArray:
        """Basis functions (or their u-derivatives) at normalised times.

        Parameters
        ----------
        u : array, shape (m,)
            Normalised times in [0, 1].
        derivative : int
            Order of the derivative with respect to ``u``.

        Returns
        -------
        G : array, shape (7, 1 + s_max, m)
            ``G[:, 0]`` is ``S_0``, ``G[:, i]`` is ``S_i`` (rad per u^derivative).
        """
        u = np.asarray(u, dtype=float)
        a, b = self.window
        span = b - a
        uu = a + span * u  # the motion's u in [0, 1] runs over the window of the basis time
        vals = self.spline(uu, nu=derivative) * span**derivative if derivative else self.spline(uu)
        return vals.T.reshape(N_JOINTS, 1 + self.n_components, u.size)


def auto_window_end(basis: FunctionalBasis, *, prefer_full: float = 0.9) -> float:
    """End ``b`` of the window ``[0, b]`` that gives the first component the most net displacement.

    ``b = argmax_u min_j |S_1j(u) - S_1j(0)|`` over the grid (the worst joint
    decides, since eq. 15 divides by each joint's displacement), except that
    the full window (``b = 1``) is kept when its displacement is at least
    ``prefer_full`` times that maximum (a point-to-point basis then gives the
    paper's model unchanged).
    """
    c = basis.components[:, 0]  # (7, n)
    disp = np.abs(c - c[:, :1]).min(axis=0)  # (n,)
    best = int(np.argmax(disp))
    if disp[-1] >= prefer_full * disp[best] or best == 0:
        return 1.0
    return float(basis.t_norm[best])


def evaluate_trajectory(design: FloatArray, q_bar: FloatArray, alpha: FloatArray, *, offset: bool = True) -> FloatArray:
    """Joint trajectory from design arrays: eq. (10) at the design's sample times.

    Parameters
    ----------
    design : array, shape (7, 1 + s_max, m)
        Output of :meth:`BasisInterpolant.evaluate` (any derivative order).
    q_bar : array, shape (7,)
        Average posture (rad); only added for the zeroth derivative (``offset``).
    alpha : array, shape (7, M)
        Weights of components ``1..M`` (dimensionless; components carry rad).
    offset : bool
        Add ``q_bar`` (True for positions, False for derivatives).

    Returns
    -------
    q : array, shape (m, 7)
    """
    alpha = np.asarray(alpha, dtype=float)
    M = alpha.shape[1]
    q = design[:, 0] + np.einsum("jk,jkm->jm", alpha, design[:, 1 : 1 + M])
    if offset:
        q = q + np.asarray(q_bar, dtype=float)[:, None]
    return q.T


@dataclass(frozen=True)
class Trajectory:
    """One planned motion: eq. (10) with fixed weights over a duration.

    Attributes
    ----------
    interpolant : BasisInterpolant
    q_bar : array, shape (7,)
        Average posture (rad).
    alpha : array, shape (7, M)
        Component weights.
    duration_s : float
        ``t'_fin``.
    """

    interpolant: BasisInterpolant
    q_bar: FloatArray
    alpha: FloatArray
    duration_s: float

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration must be positive, got {self.duration_s}")
        if self.alpha.shape[1] > self.interpolant.n_components:
            raise ValueError(f"alpha has {self.alpha.shape[1]} components, the basis {self.interpolant.n_components}")

    @property
    def M(self) -> int:
        return int(self.alpha.shape[1])

    def sample_times(self, n: int) -> FloatArray:
        """``n`` evenly spaced times on [0, duration] (s), shape (n,)."""
        return np.linspace(0.0, self.duration_s, n)

    def derivative(self, time_s: FloatArray, order: int = 0) -> FloatArray:
        """``d^order q / dt^order`` at times ``time_s`` (s), shape (m, 7), rad/s^order.

        Times outside [0, duration] are clipped to the interval (the motion
        holds its start and goal poses).
        """
        u = np.clip(np.asarray(time_s, dtype=float) / self.duration_s, 0.0, 1.0)
        design = self.interpolant.evaluate(u, order)
        return evaluate_trajectory(design, self.q_bar, self.alpha, offset=order == 0) / self.duration_s**order

    def positions(self, time_s: FloatArray) -> FloatArray:
        """Joint angles q(t), shape (m, 7), rad."""
        return self.derivative(time_s, 0)

    def speeds(self, time_s: FloatArray) -> FloatArray:
        """Joint speeds, shape (m, 7), rad/s."""
        return self.derivative(time_s, 1)

    def jerk(self, time_s: FloatArray) -> FloatArray:
        """Joint jerk, shape (m, 7), rad/s^3."""
        return self.derivative(time_s, 3)

    def endpoints(self) -> tuple[FloatArray, FloatArray]:
        """q(0) and q(t'_fin), each shape (7,)."""
        q = self.positions(np.array([0.0, self.duration_s]))
        return q[0], q[1]
