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

**Reach window and minimum-jerk time warp (beyond the paper).** A window cut
out of a rest-to-rest basis mid-motion has two defects on its own: ``[0, b]``
starts with the basis's idle phase (the trials start at rest and only then
set off), and at the cut ``b`` the basis still moves (the manipulation that
follows), so the planned motion arrives with nonzero speed. Hence

* :func:`reach_window` chooses ``[a, b]`` from the basis's speed measure
  ``m(u) = ||S_0'(u)|| / max||S_0'|| + ||S_1'(u)|| / max||S_1'||``:
  ``a`` is the motion onset (first ``u`` with ``m(u) >= onset_frac *
  m(u_peak)``, ``u_peak`` the first peak of ``m``), ``b`` the first local
  minimum of ``m`` after that peak (the end of the reach, where the mean
  motion and the first mode are nearest to stationary) at which ``S_1`` still
  has, for every joint, a net displacement of at least ``min_disp_frac``
  times the best one (eq. 15 divides by it);
* the motion's time is mapped onto the window through the minimum-jerk
  time scaling ``h(u) = 10 u^3 - 15 u^4 + 6 u^5`` (Flash and Hogan 1985):
  ``u_basis = phi(u) = a + (b - a) h(u)``. ``phi(0) = a``, ``phi(1) = b``, so
  eq. (13)-(16) and every endpoint constraint are unchanged, and eq. (10)
  stays linear in ``(q_bar, alpha)``; but ``phi' = phi'' = 0`` at both ends,
  so the planned motion starts and ends at rest with zero acceleration (the
  boundary conditions of a human point-to-point movement) whatever the basis
  does at the cut. The joint-space *path* is that of the linear window; only
  its timing changes. Derivatives follow Faa di Bruno:
  ``g' = S' phi'``, ``g'' = S'' phi'^2 + S' phi''``,
  ``g''' = S''' phi'^3 + 3 S'' phi' phi'' + S' phi'''``.

  Note: the speed profile is ``S'(phi(u)) (b - a) h'(u)`` and
  ``h'(u) = 30 u^2 (1 - u)^2`` *is* the minimum-jerk speed shape, so the
  minimum-jerk R^2 of :mod:`pipeline.core.motion.humanlike` improves partly by
  construction; the number of speed peaks and the jerk come from the basis.
  The warp is applied to cropped windows only (``warp="auto"``): the full
  window of a point-to-point basis already starts and ends at rest (the
  paper's model is left as it is).

Weights are stored as ``alpha`` of shape (7, M): column ``i - 1`` is the
vector ``alpha_i``. Everything is linear in ``(q_bar, alpha)``, so the
planner precomputes "design" arrays of the basis at its sample times once and
evaluates trajectories with one ``einsum``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.signal import find_peaks

from pipeline.config.plan import BasisWindow, TimeWarp, parse_basis_window
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.types import FloatArray

#: Degree of the interpolant of the grid basis (see the module docstring).
SPLINE_DEGREE = 5

#: Time maps of the motion onto its basis window (see the module docstring); ``auto`` chooses one.
WARPS = (TimeWarp.linear, TimeWarp.minjerk)


def _check_window(window: tuple[float, float]) -> tuple[float, float]:
    a, b = float(window[0]), float(window[1])
    if not (0.0 <= a < b <= 1.0):
        raise ValueError(f"basis window must satisfy 0 <= start < end <= 1, got {window}")
    return a, b


def resolve_warp(warp: str, window: tuple[float, float]) -> TimeWarp:
    """``auto`` -> ``minjerk`` for a cropped window, ``linear`` for the full one ``[0, 1]``."""
    if warp == TimeWarp.auto:
        return TimeWarp.linear if (window[0] <= 0.0 and window[1] >= 1.0) else TimeWarp.minjerk
    if warp not in WARPS:
        raise ValueError(f"time warp must be auto or one of {[str(w) for w in WARPS]}, got {warp!r}")
    return TimeWarp(warp)


def minimum_jerk_scaling(u: FloatArray, derivative: int = 0) -> FloatArray:
    """``h(u) = 10 u^3 - 15 u^4 + 6 u^5`` or its derivative (order 0-3), shape of ``u``."""
    u = np.asarray(u, dtype=float)
    if derivative == 0:
        return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    if derivative == 1:
        return 30.0 * u**2 * (1.0 - u) ** 2
    if derivative == 2:
        return 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    if derivative == 3:
        return 60.0 * (1.0 - 6.0 * u + 6.0 * u**2)
    raise ValueError(f"derivatives of order 0-3 are implemented, got {derivative}")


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
    warp: TimeWarp = TimeWarp.linear  # linear | minjerk (module docstring)

    @classmethod
    def from_basis(cls, basis: FunctionalBasis, window: tuple[float, float] = (0.0, 1.0), *,
                   warp: str) -> BasisInterpolant:
        """Interpolate ``basis``; the motion spans ``window`` of its time through ``warp``.

        ``warp`` is a :class:`~pipeline.config.plan.TimeWarp` (``plan.time_warp``);
        ``auto``: the minimum-jerk time scaling on a cropped window, the
        linear map (the paper's) on the full one.
        """
        t = np.asarray(basis.t_norm, dtype=float)
        if t.size < SPLINE_DEGREE + 1:
            raise DataError(f"basis grid has {t.size} samples; at least {SPLINE_DEGREE + 1} are needed")
        if np.any(np.diff(t) <= 0):
            raise DataError("basis t_norm is not strictly increasing")
        if abs(t[0]) > 1e-9 or abs(t[-1] - 1.0) > 1e-9:
            raise DataError(f"basis t_norm must span [0, 1], got [{t[0]:g}, {t[-1]:g}]")
        values = np.concatenate([basis.mean_rad[:, None, :], basis.components], axis=1)  # (7, 1+s, n)
        spline = make_interp_spline(t, values.reshape(-1, t.size).T, k=SPLINE_DEGREE)
        a, b = _check_window(window)
        return cls(basis=basis, spline=spline, window=(a, b), warp=resolve_warp(warp, (a, b)))

    def windowed(self, window: tuple[float, float], *, warp: str) -> BasisInterpolant:
        """The same basis with the motion mapped onto ``[window[0], window[1]]`` of its time."""
        a, b = _check_window(window)
        return BasisInterpolant(basis=self.basis, spline=self.spline, window=(a, b), warp=resolve_warp(warp, (a, b)))

    @property
    def n_components(self) -> int:
        """``s_max`` of the basis."""
        return self.basis.n_components

    def evaluate(self, u: FloatArray, derivative: int = 0) -> FloatArray:
        """Basis functions (or their u-derivatives) at normalised times.

        Parameters
        ----------
        u : array, shape (m,)
            Normalised times in [0, 1].
        derivative : int
            Order of the derivative with respect to ``u`` (0-3 with the
            minimum-jerk warp, any order with the linear one).

        Returns
        -------
        G : array, shape (7, 1 + s_max, m)
            ``G[:, 0]`` is ``S_0``, ``G[:, i]`` is ``S_i`` (rad per u^derivative).
        """
        u = np.asarray(u, dtype=float)
        a, b = self.window
        span = b - a
        if self.warp == TimeWarp.linear:
            uu = a + span * u  # the motion's u in [0, 1] runs over the window of the basis time
            vals = self.spline(uu, nu=derivative) * span**derivative if derivative else self.spline(uu)
        else:  # minimum-jerk time scaling phi(u) = a + span h(u); chain rule (Faa di Bruno) up to order 3
            uu = a + span * minimum_jerk_scaling(u)
            if derivative == 0:
                vals = self.spline(uu)
            else:
                p1 = (span * minimum_jerk_scaling(u, 1))[:, None]
                p2 = (span * minimum_jerk_scaling(u, 2))[:, None] if derivative >= 2 else None
                if derivative == 1:
                    vals = self.spline(uu, nu=1) * p1
                elif derivative == 2:
                    vals = self.spline(uu, nu=2) * p1**2 + self.spline(uu, nu=1) * p2
                elif derivative == 3:
                    p3 = (span * minimum_jerk_scaling(u, 3))[:, None]
                    vals = (self.spline(uu, nu=3) * p1**3 + 3.0 * self.spline(uu, nu=2) * p1 * p2
                            + self.spline(uu, nu=1) * p3)
                else:
                    raise ValueError(f"the minimum-jerk warp has derivatives of order 0-3, got {derivative}")
        G: FloatArray = vals.T.reshape(N_JOINTS, 1 + self.n_components, u.size)
        return G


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


def basis_speed_measure(basis: FunctionalBasis, u: FloatArray) -> FloatArray:
    """``m(u) = ||S_0'(u)|| / max ||S_0'|| + ||S_1'(u)|| / max ||S_1'||`` on a grid ``u`` (shape (n,)).

    Dimensionless; the norms are over joints, the maxima over ``u``. It is
    small where both the mean motion and the first mode (the two terms of
    the free motion, eq. 14) are near-stationary.
    """
    d = BasisInterpolant.from_basis(basis, warp=TimeWarp.linear).evaluate(np.asarray(u, dtype=float), 1)
    s0 = np.linalg.norm(d[:, 0], axis=0)
    s1 = np.linalg.norm(d[:, 1], axis=0)
    measure: FloatArray = s0 / max(float(s0.max()), 1e-300) + s1 / max(float(s1.max()), 1e-300)
    return measure


def reach_window(
    basis: FunctionalBasis,
    *,
    warp: str = TimeWarp.minjerk,
    onset_frac: float = 0.05,
    min_disp_frac: float = 0.5,
    n_grid: int = 1001,
) -> tuple[float, float]:
    """The reach phase ``[a, b]`` of a rest-to-rest basis (module docstring).

    With ``m`` the :func:`basis_speed_measure` and ``u_peak`` its first
    prominent peak:

    * ``b`` is the first local minimum of ``m`` after ``u_peak`` at which
      the worst joint's net displacement ``min_j |S_1j(b) - S_1j(0)|`` is at
      least ``min_disp_frac`` times its maximum over ``u`` (eq. 15 divides by
      it): the end of the reach, where the basis is nearest to stationary.
    * ``a`` depends on the time map. With the ``linear`` map the motion
      starts with the basis's speed at ``a``, so ``a`` is the motion onset,
      the first ``u`` with ``m(u) >= onset_frac * m(u_peak)`` (5 %, the usual
      kinematic onset threshold). With the ``minjerk`` map the time scaling
      itself accelerates from rest, and starting at the basis's onset would
      add the basis's own slow start to it (a longer idle start); so ``a``
      is the first ``u`` before ``u_peak`` where the basis is as fast as at
      ``b``, ``m(a) = m(b)`` (but never before the onset): both cuts are made
      at the same speed level, and the warp brings both to rest. No further
      parameter.

    Parameters
    ----------
    basis : FunctionalBasis
    warp : str
        ``linear`` or ``minjerk``: the time map the window is used with.
    onset_frac : float
        Onset threshold of the ``linear`` map (fraction of ``m(u_peak)``).
    min_disp_frac : float
        Admissible ends: the fraction of the best net displacement of ``S_1``.
    n_grid : int
        Samples of ``u`` on which ``m`` is searched.

    Returns
    -------
    (a, b) : tuple of float
        ``(0, 1)`` when ``S_1`` gives its largest net displacement at the end
        (a point-to-point basis: the paper's model); ``(0, auto_window_end)``
        when ``m`` has no prominent peak or no admissible minimum.
    """
    if warp not in WARPS:
        raise ValueError(f"warp must be one of {[str(w) for w in WARPS]}, got {warp!r}")
    if auto_window_end(basis) >= 1.0:
        return (0.0, 1.0)
    u = np.linspace(0.0, 1.0, n_grid)
    m = basis_speed_measure(basis, u)
    peaks, _ = find_peaks(m, prominence=0.1 * float(m.max()))
    if peaks.size == 0:
        return (0.0, auto_window_end(basis))
    first = int(peaks[0])
    c1 = BasisInterpolant.from_basis(basis, warp=TimeWarp.linear).evaluate(u)[:, 1]  # (7, n)
    disp = np.abs(c1 - c1[:, :1]).min(axis=0)  # worst joint's net displacement from the rest pose
    minima, _ = find_peaks(-m)
    ok = minima[(minima > first) & (disp[minima] >= min_disp_frac * float(disp.max()))]
    if ok.size == 0:
        return (0.0, auto_window_end(basis))
    ib = int(ok[0])
    onset = onset_frac * float(m[first])
    # the minjerk map cuts at the speed level of b, but never before the onset
    level = onset if warp == TimeWarp.linear else min(max(float(m[ib]), onset), float(m[first]))
    ia = int(np.flatnonzero(m[: first + 1] >= level)[0])
    return (float(u[ia]), float(u[ib]))


def resolve_window(
    value: str | BasisWindow | tuple[float, float], basis: FunctionalBasis | None, warp: str
) -> tuple[float, float]:
    """``plan.basis_window`` -> ``(a, b)``: ``full``, ``auto``, ``reach`` (need the basis) or ``"a,b"``.

    ``auto`` is ``[0, b]`` with :func:`auto_window_end`, ``reach`` the reach
    phase of :func:`reach_window` for the time map ``warp`` (``plan.time_warp``;
    ``auto`` means ``minjerk`` there, since the reach window is cropped);
    without a basis both give ``(0, 1)``.
    """
    choice = value if isinstance(value, tuple) else parse_basis_window(value)
    if choice is None:
        raise ValueError(f"basis window {value!r}: use full, auto, reach or 'a,b' with 0 <= a < b <= 1")
    if isinstance(choice, tuple):
        return (float(choice[0]), float(choice[1]))
    if choice == BasisWindow.full or basis is None:
        return (0.0, 1.0)
    if choice == BasisWindow.auto:
        return (0.0, auto_window_end(basis))
    return reach_window(basis, warp=TimeWarp.linear if warp == TimeWarp.linear else TimeWarp.minjerk)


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
    trajectory: FloatArray = q.T
    return trajectory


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
        """Components enrolled (columns of ``alpha``)."""
        return int(self.alpha.shape[1])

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
