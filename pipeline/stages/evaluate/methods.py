"""Motion generators compared by the evaluation: start pose, goal pose, duration -> joint motion.

Every method answers the same question: given a start pose ``q0`` (7,) rad,
a goal pose ``q1`` (7,) rad, a duration ``T`` (s) and sample times
``time_s`` (m,) s, return the joint motion ``q(time_s)`` (m, 7) rad. Times
outside ``[0, T]`` are clipped (the motion holds its start and goal). Each
method has a stable name (:data:`METHOD_NAMES`); ``u = t / T`` is normalised
time.

* ``min_jerk``: per joint, ``q(u) = q0 + (q1 - q0) h(u)``,
  ``h(u) = 10 u^3 - 15 u^4 + 6 u^5`` (Flash and Hogan 1985): the quintic with
  zero speed and acceleration at both ends that minimises the integrated
  squared jerk.
* ``linear``: per joint, ``q(u) = q0 + (q1 - q0) u``.
* ``fpca_map`` (beyond the paper): the most probable motion of eq. (5)/(10),
  ``q_j(u) = qbar_j + S_0j(u) + sum_i alpha_ji S_ij(u)``, under a Gaussian
  prior over the vector ``z`` of each trial's ``(qbar_j, alpha_j1..alpha_js)``
  of all 7 joints (``d = 7 (1 + s)`` numbers, joint-major: ``z.reshape(7, 1 + s)``),
  mean ``mu`` and full covariance ``Sigma`` (across joints and components)
  estimated from the training scores with Ledoit-Wolf shrinkage of their
  *correlation* (:func:`shrunk_covariance`: each of the ``d`` numbers
  standardised first, so the shrinkage target is the diagonal of the sample
  variances, not one common variance: ``qbar`` in rad^2 and the small
  higher-order ``alpha`` would otherwise be pulled to the same scale, and a
  few training trials would give the high components a variance they do not
  have). The two
  endpoint conditions are linear in ``z``:

  .. math::

      A z = y, \\qquad A = \\begin{bmatrix} E(u_0) \\\\ E(u_1) \\end{bmatrix}, \\quad
      y = \\begin{bmatrix} q_0 - S_0(u_0) \\\\ q_1 - S_0(u_1) \\end{bmatrix},

  with ``E(u)`` (7, d) the block-diagonal rows ``[1, S_1j(u), ..., S_sj(u)]``
  and ``u_0 = a``, ``u_1 = b`` the ends of the basis window (``[0, 1]``: the
  paper's eq. 13). The Gaussian conditioned exactly on ``A z = y`` has mean

  .. math::

      z^* = \\mu + \\Sigma A^T (A \\Sigma A^T)^{-1} (y - A \\mu),

  the most probable ``z`` meeting both poses (it minimises the Mahalanobis
  distance ``(z - mu)^T Sigma^-1 (z - mu)`` subject to ``A z = y``). With one
  component (``s = 1``) ``A`` is square, ``z^*`` does not depend on the
  prior and it is the paper's closed form (eq. 15-16, with the ``S_0(0)``
  term eq. 13 implies). ``K = Sigma A^T (A Sigma A^T)^-1`` (d, 14) and
  ``mu - K A mu`` are computed once, so a motion costs a (d, 14) product and
  one evaluation of the basis at the sample times (cached for repeated
  sample grids); one step of iterative refinement keeps ``A z^* = y`` to
  rounding.
* ``fpca_map_personal`` (beyond the paper and any published tool): ``fpca_map``
  with the population prior replaced by the held-out person's own, learnt
  from ``k`` of their *other* repetitions of the task
  (:func:`fit_person_covariances`, :func:`personal_prior`): a hierarchical
  Gaussian in which the score vector of person ``p``'s repetition ``r`` is

  .. math::

      z_{pr} = \\mu + b_p + e_{pr}, \\qquad b_p \\sim N(0, \\Sigma_b), \\qquad
      e_{pr} \\sim N(0, \\Sigma_w),

  with ``mu`` the training trials' mean (``fpca_map``'s), ``Sigma_w`` the
  within-person covariance pooled over the ``P`` training people
  (``N`` trials, person means ``zbar_p`` of ``n_p`` trials):

  .. math::

      \\hat\\Sigma_w = \\frac{1}{N - P} \\sum_p \\sum_r (z_{pr} - \\bar z_p)(z_{pr} - \\bar z_p)^T,

  and ``Sigma_b`` the method-of-moments between-person covariance, the
  covariance of the person means less the within-person part they carry:

  .. math::

      \\hat\\Sigma_b = \\Big[\\frac{1}{P - 1} \\sum_p (\\bar z_p - \\bar z)(\\bar z_p - \\bar z)^T
      - \\overline{n^{-1}}\\, \\hat\\Sigma_w\\Big]_+, \\qquad \\overline{n^{-1}} = \\frac{1}{P}\\sum_p \\frac{1}{n_p},

  ``[.]_+`` the projection onto the positive semi-definite matrices
  (negative eigenvalues set to 0). Both are then shrunk towards their
  diagonal like ``fpca_map``'s prior (the correlations shrunk, the variances
  kept: ``(1 - lambda) S + lambda diag(S)``, ``lambda`` the fixed
  ``evaluate.personal_shrinkage`` or the Ledoit-Wolf estimate of the standardised
  within-person residuals and person-mean deviations; a setting of its own,
  not ``fpca_map``'s ``evaluate.shrinkage``). The shrunk ``Sigma_b`` is then
  multiplied by ``evaluate.personal_between_scale`` (``c``, 1 by default). The
  moment estimate is unbiased, but a plug-in from a few training people
  ignores its own uncertainty, and the posterior below then trusts the
  population more than a new person warrants; ``c > 1`` is the empirical-Bayes
  correction, chosen by leave-one-subject-out like the shrinkage (``c -> inf``
  gives the person's own mean, ``c = 0`` ``fpca_map``). Given the person's
  ``k`` repetitions' scores ``y_1..y_k`` (mean ``ybar``; each repetition
  projected onto the group's basis exactly as the training scores are,
  :func:`project_scores`), the offset's posterior is Gaussian,

  .. math::

      G = \\Sigma_b (\\Sigma_b + \\Sigma_w / k)^{-1}, \\qquad
      E[b_p \\mid y] = G (\\bar y - \\mu), \\qquad
      \\mathrm{Cov}[b_p \\mid y] = \\Sigma_b - G \\Sigma_b,

  and a new repetition of the person's has the prior
  ``N(mu + E[b_p | y], Sigma_w + Cov[b_p | y])``, which is then conditioned on
  start and goal exactly as ``fpca_map``'s. As ``k`` grows, ``G -> I``: the
  prior's mean goes to the person's own mean and its covariance to
  ``Sigma_w``; with ``Sigma_b = 0`` nothing is learnt from the person and the
  prior is ``N(mu, Sigma_w)`` (``fpca_map``'s, when ``Sigma_w`` is its
  covariance). The ``k`` repetitions are never the scored trial.
* ``promp``: a probabilistic movement primitive
  (:class:`movement_primitives.promp.ProMP`, Paraschos et al. 2013), one
  weight vector per training segment by the library's ridge regression
  (:meth:`ProMP.weights`) on segments resampled to a common length on
  normalised time, a Gaussian over the weights (sample mean; covariance
  ``per_joint``, the default: each joint's weights have their own sample
  covariance and joints are independent, the independent-DoF ProMP; or
  ``full``: across joints, the same shrunk covariance as ``fpca_map``'s
  prior; plus ``weight_ridge`` I either way), conditioned on ``q(0) = q0``
  then ``q(1) = q1`` with :meth:`ProMP.condition_position` and observation
  covariance ``noise_std_rad^2 I`` (its own noise setting: the endpoints are
  met to about that accuracy, not exactly); the motion is the conditioned
  mean.
* ``dmp``: a discrete dynamical movement primitive
  (:class:`movement_primitives.dmp.DMP`, Ijspeert et al. 2013), one
  transformation system per joint sharing one canonical system, its forcing
  term imitated (:meth:`DMP.imitate`) from the mean of the training segments on
  normalised time (imitation is linear in the demonstration, so this is the
  mean of the per-segment forcing weights), then run open loop from ``q0`` to
  the goal ``q1`` with the segment's duration as its execution time. A DMP
  converges to its goal rather than being pinned to it: the goal is met to
  the spring-damper's residual at ``t = T`` (``alpha_y``: larger is tighter).
  The library's transformation system, ``T^2 y'' = alpha_y (beta_y (g - y) -
  T y' [- beta_y (g - y_0) x]) + f(x)`` with the phase ``x`` a function of
  ``t / T`` only and a forcing term not scaled by ``g - y_0``, is linear in
  ``(y, y', y_0, g)``, and on normalised time ``u = t / T`` it does not contain
  ``T`` (nor do the library's RK4 steps of ``dt = T / (n - 1)``). So its roll-out is
  ``y(u) = F(u) + a(u) y_0 + b(u) g`` per joint, and three roll-outs by the
  library per model (:meth:`DMP.open_loop`, over ``[0, 1]``: start and goal 0,
  start 1, goal 1) give every start, goal and duration exactly, to rounding
  (a test checks it against the library run at the segment's own duration).

**Human floors** (references, not planners): :class:`BlendedTemplate` takes a
human segment on normalised time, resamples it at the scored segment's
``u = t / T`` and adds the linear blend
``(1 - u) (q0 - r(0)) + u (q1 - r(1))`` (:func:`endpoint_corrected`), so it
starts and ends exactly at the scored start and goal. ``human_repeat`` is
one template per other repetition of the same person and task,
``human_others`` the mean of the training people's segments of the task.

The basis itself is not interpolated here: ``fpca_map`` takes a callable
that evaluates ``S_0..S_smax`` on basis time (the evaluation passes
:meth:`pipeline.core.motion.trajectory.BasisInterpolant.evaluate`, the
interpolant the plan stage uses too).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.linalg
from movement_primitives.dmp import DMP
from movement_primitives.promp import ProMP
from sklearn.covariance import LedoitWolf, ShrunkCovariance, ledoit_wolf_shrinkage

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.motion.functional_pca import quadrature_weights, time_average
from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.vocabulary.types import FloatArray

#: The methods' stable names.
METHOD_NAMES = ("min_jerk", "linear", "fpca_map", "promp", "dmp")

#: Evaluates the basis on basis time: ``u`` (m,) in [0, 1] -> ``S_0..S_smax`` (7, 1 + s_max, m), rad.
BasisValues = Callable[[FloatArray], FloatArray]


def check_method_name(name: str) -> str:
    """``name`` if it is one of :data:`METHOD_NAMES`, else :class:`ValueError`."""
    if name not in METHOD_NAMES:
        raise ValueError(f"unknown motion method {name!r}; the methods are {', '.join(METHOD_NAMES)}")
    return name


class MotionMethod(Protocol):
    """What every method offers: a stable ``name`` and :meth:`generate`."""

    @property
    def name(self) -> str:
        """The method's stable name, one of :data:`METHOD_NAMES`."""
        ...

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """Motion from ``q0`` (7,) to ``q1`` (7,) rad over ``duration_s`` s at ``time_s`` (m,) s -> (m, 7) rad."""
        ...


def _normalised_time(duration_s: float, time_s: FloatArray) -> FloatArray:
    if not duration_s > 0:
        raise ValueError(f"duration must be positive, got {duration_s}")
    return np.clip(np.asarray(time_s, dtype=float) / duration_s, 0.0, 1.0)


def _poses(q0: FloatArray, q1: FloatArray) -> tuple[FloatArray, FloatArray]:
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if q0.shape != (N_JOINTS,) or q1.shape != (N_JOINTS,):
        raise ValueError(f"start and goal must have shape (7,), got {q0.shape} and {q1.shape}")
    return q0, q1


@dataclass(frozen=True)
class MinimumJerk:
    """Per-joint quintic minimum-jerk motion (Flash and Hogan 1985; module docstring)."""

    name: str = field(default="min_jerk", init=False)

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """``q0 + (q1 - q0) (10 u^3 - 15 u^4 + 6 u^5)``, shape (m, 7), rad."""
        q0, q1 = _poses(q0, q1)
        u = _normalised_time(duration_s, time_s)
        h = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        return q0 + np.outer(h, q1 - q0)


@dataclass(frozen=True)
class Linear:
    """Per-joint linear motion in normalised time (module docstring)."""

    name: str = field(default="linear", init=False)

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """``q0 + (q1 - q0) u``, shape (m, 7), rad."""
        q0, q1 = _poses(q0, q1)
        return q0 + np.outer(_normalised_time(duration_s, time_s), q1 - q0)


# --------------------------------------------------------------------------- fpca_map


@dataclass(frozen=True)
class ScorePrior:
    """Gaussian over the per-trial score vector ``z`` (joint-major, ``z.reshape(7, 1 + s)``).

    Attributes
    ----------
    mean : array, shape (d,), d = 7 (1 + s)
        ``mu``: ``qbar_j`` in rad, ``alpha_ji`` in rad sqrt(normalised time).
    cov : array, shape (d, d)
        ``Sigma``: Ledoit-Wolf shrunk covariance (plus ``ridge`` I if it was singular).
    n_components : int
        ``s``: components per joint.
    shrinkage : float
        Ledoit-Wolf shrinkage coefficient (0 = sample covariance, 1 = scaled identity).
    ridge : float
        What was added to the diagonal because the shrunk covariance was
        singular (0 if it was not).
    n_trials : int
        Training trials.
    """

    mean: FloatArray
    cov: FloatArray
    n_components: int
    shrinkage: float
    ridge: float
    n_trials: int

    @property
    def regularised(self) -> bool:
        return self.ridge > 0


def score_vectors(q_bar: FloatArray, alpha: FloatArray, n_components: int | None = None) -> FloatArray:
    """Stack eq. (5)-(6) scores into joint-major vectors ``z`` (n, 7 (1 + s)).

    Parameters
    ----------
    q_bar : array, shape (n, 7)
        Time-averaged postures (rad).
    alpha : array, shape (n, 7, s_max)
        Component weights.
    n_components : int, optional
        ``s <= s_max`` components kept (all by default).
    """
    q_bar = np.asarray(q_bar, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    s = alpha.shape[2] if n_components is None else int(n_components)
    if not 1 <= s <= alpha.shape[2]:
        raise ValueError(f"n_components must lie in 1..{alpha.shape[2]}, got {s}")
    if q_bar.shape != alpha.shape[:2] or q_bar.shape[1] != N_JOINTS:
        raise ValueError(f"q_bar (n, 7) and alpha (n, 7, s_max) disagree: {q_bar.shape}, {alpha.shape}")
    return np.concatenate([q_bar[:, :, None], alpha[:, :, :s]], axis=2).reshape(q_bar.shape[0], -1)


def shrunk_covariance(x: FloatArray, shrinkage: float | None = None) -> tuple[FloatArray, FloatArray, float]:
    """Mean (d,), Ledoit-Wolf shrunk covariance (d, d) of the correlation, and the shrinkage, of samples ``x`` (n, d).

    Each column is standardised by its sample standard deviation, Ledoit-Wolf
    (:class:`sklearn.covariance.LedoitWolf`) shrinks the correlation matrix
    towards the identity, and the result is scaled back: the variances are the
    sample variances, the correlations are shrunk. A constant column is left
    unscaled (standard deviation taken as 1): it gets only the shrinkage
    target's share of variance. ``shrinkage`` in [0, 1] fixes the coefficient
    instead of estimating it (:class:`sklearn.covariance.ShrunkCovariance`,
    the same target).
    """
    x = np.asarray(x, dtype=float)
    mean = x.mean(axis=0)
    sd = x.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    if shrinkage is None:
        lw = LedoitWolf(assume_centered=False).fit((x - mean) / sd)
        corr, coef = np.asarray(lw.covariance_, dtype=float), float(lw.shrinkage_)
    else:
        fixed = ShrunkCovariance(shrinkage=float(shrinkage), assume_centered=False).fit((x - mean) / sd)
        corr, coef = np.asarray(fixed.covariance_, dtype=float), float(shrinkage)
    return mean, corr * np.outer(sd, sd), coef


def fit_score_prior(
    q_bar: FloatArray, alpha: FloatArray, n_components: int | None = None, *, min_eig_rel: float = 1e-10,
    shrinkage: float | None = None,
) -> ScorePrior:
    """Ledoit-Wolf Gaussian prior over the training scores (module docstring).

    Parameters
    ----------
    q_bar : array, shape (n, 7)
    alpha : array, shape (n, 7, s_max)
        Training trials' scores (``TrialScores.q_bar``, ``TrialScores.alpha``).
    n_components : int, optional
        Components per joint (all by default).
    min_eig_rel : float
        The shrunk covariance counts as singular when its smallest eigenvalue
        is below ``min_eig_rel`` times its largest; it then gets
        ``ridge = min_eig_rel * max eigenvalue`` on the diagonal (reported in
        :attr:`ScorePrior.ridge`). Shrinkage makes this rare: it happens when
        the shrinkage estimate is 0 and the sample covariance is singular.
    shrinkage : float, optional
        A fixed shrinkage coefficient in [0, 1] (:func:`shrunk_covariance`); the Ledoit-Wolf estimate by default.
    """
    z = score_vectors(q_bar, alpha, n_components)
    if z.shape[0] < 2:
        raise ValueError(f"a score prior needs at least two training trials, got {z.shape[0]}")
    if not np.all(np.isfinite(z)):
        raise ValueError("training scores have non-finite values")
    mean, cov, shrinkage = shrunk_covariance(z, shrinkage)
    eig = np.linalg.eigvalsh(cov)
    ridge = 0.0
    top = max(float(eig[-1]), 1e-300)
    if eig[0] < min_eig_rel * top:
        ridge = min_eig_rel * top - min(float(eig[0]), 0.0)
        cov = cov + ridge * np.eye(cov.shape[0])
    return ScorePrior(mean=mean, cov=cov, n_components=z.shape[1] // N_JOINTS - 1,
                      shrinkage=shrinkage, ridge=ridge, n_trials=z.shape[0])


def endpoint_rows(e: FloatArray) -> FloatArray:
    """``E(u)`` (7, 7 (1 + s)) from basis values at one time ``e`` (7, 1 + s): ``q(u) - S_0(u) = E(u) z``."""
    n_j, k = e.shape
    rows = np.zeros((n_j, n_j * k))
    for j in range(n_j):
        rows[j, j * k] = 1.0
        rows[j, j * k + 1 : (j + 1) * k] = e[j, 1:]
    return rows


@dataclass
class FpcaMap:
    """``fpca_map``: the prior's most probable motion through start and goal (module docstring).

    Parameters
    ----------
    prior : ScorePrior
    basis_values : callable
        ``u`` (m,) basis time in [0, 1] -> ``S_0..S_smax`` (7, 1 + s_max, m) rad,
        with ``s_max >= prior.n_components``.
    window : (a, b)
        The motion's normalised time ``[0, 1]`` runs linearly over ``[a, b]``
        of the basis time (``0 <= a < b <= 1``; ``(0, 1)`` is the paper's model).
        To use another time map, pass a ``basis_values`` that applies it and
        keep ``window=(0, 1)``.
    min_delta : float
        A joint whose components all satisfy ``|S_ij(b) - S_ij(a)| < min_delta``
        cannot move between different start and goal: :class:`ValueError`.
    """

    prior: ScorePrior
    basis_values: BasisValues
    window: tuple[float, float] = (0.0, 1.0)
    min_delta: float = 1e-6
    name: str = field(default="fpca_map", init=False)

    def __post_init__(self) -> None:
        a, b = float(self.window[0]), float(self.window[1])
        if not 0.0 <= a < b <= 1.0:
            raise ValueError(f"basis window must satisfy 0 <= a < b <= 1, got {self.window}")
        self.window = (a, b)
        s = self.prior.n_components
        ends = np.asarray(self.basis_values(np.array([a, b])), dtype=float)
        if ends.ndim != 3 or ends.shape[0] != N_JOINTS or ends.shape[1] < 1 + s or ends.shape[2] != 2:
            raise ValueError(f"basis_values must return (7, 1 + s_max >= {1 + s}, m), got {ends.shape}")
        ends = ends[:, : 1 + s]
        delta = np.abs(ends[:, 1:, 1] - ends[:, 1:, 0]).max(axis=1)
        stuck = [int(j) + 1 for j in np.flatnonzero(delta < self.min_delta)]
        if stuck:
            raise ValueError(f"joints {stuck}: no component moves between basis times {a:g} and {b:g}; "
                             "start and goal cannot both be met (choose another window)")
        A = np.vstack([endpoint_rows(ends[:, :, 0]), endpoint_rows(ends[:, :, 1])])  # (14, d), eq. 13
        sigma_at = self.prior.cov @ A.T  # (d, 14)
        chol = scipy.linalg.cho_factor(A @ sigma_at)
        self._A = A
        self._K = scipy.linalg.cho_solve(chol, sigma_at.T).T  # Sigma A^T (A Sigma A^T)^-1, (d, 14)
        self._z0 = self.prior.mean - self._K @ (A @ self.prior.mean)
        self._s0_ends = np.concatenate([ends[:, 0, 0], ends[:, 0, 1]])  # S_0(a), S_0(b), (14,)
        self._cache_key: bytes | None = None
        self._cache_design: FloatArray | None = None

    def with_prior(self, prior: ScorePrior) -> FpcaMap:
        """The same basis and window under another prior of the same size (the endpoint rows reused)."""
        if prior.n_components != self.prior.n_components:
            raise ValueError(f"the new prior has {prior.n_components} components, this map {self.prior.n_components}")
        new = copy.copy(self)
        new.prior = prior
        sigma_at = prior.cov @ self._A.T
        chol = scipy.linalg.cho_factor(self._A @ sigma_at, check_finite=False)  # the prior's values are checked
        new._K = scipy.linalg.cho_solve(chol, sigma_at.T, check_finite=False).T
        new._z0 = prior.mean - new._K @ (self._A @ prior.mean)
        new._cache_key, new._cache_design = None, None
        return new

    def scores(self, q0: FloatArray, q1: FloatArray) -> FloatArray:
        """Conditional mean ``z^*`` reshaped (7, 1 + s): column 0 ``qbar`` (rad), then ``alpha_1..alpha_s``."""
        q0, q1 = _poses(q0, q1)
        y = np.concatenate([q0, q1]) - self._s0_ends
        z = self._z0 + self._K @ y
        z = z + self._K @ (y - self._A @ z)  # one refinement step: A z = y to rounding
        return z.reshape(N_JOINTS, 1 + self.prior.n_components)

    def _design(self, u: FloatArray) -> FloatArray:
        key = u.tobytes()
        if key != self._cache_key:
            a, b = self.window
            g = np.asarray(self.basis_values(a + (b - a) * u), dtype=float)[:, : 1 + self.prior.n_components]
            self._cache_key, self._cache_design = key, g
        return self._cache_design  # type: ignore[return-value]

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """Eq. (10) with the conditional-mean scores at ``time_s`` (m,) s -> (m, 7) rad."""
        z = self.scores(q0, q1)
        g = self._design(_normalised_time(duration_s, time_s))  # (7, 1 + s, m)
        q = g[:, 0] + z[:, :1] + np.einsum("jk,jkm->jm", z[:, 1:], g[:, 1:])
        return q.T


# --------------------------------------------------------------------------- fpca_map_personal


def project_scores(basis: FunctionalBasis, curves: FloatArray, weights: FloatArray | None = None) -> FloatArray:
    """Score vectors ``z`` (n, 7 (1 + s)) of curves on the basis's grid, as the fPCA scores its training curves.

    ``curves`` (n, n_samples, 7) rad on ``basis.t_norm``: eq. 6's ``qbar_j`` by the quadrature
    weights, then ``alpha_ji = <q_j - qbar_j - S_0j, S_ij>`` in the same weighted inner product
    (:mod:`pipeline.core.motion.functional_pca`), stacked joint-major (:func:`score_vectors`).
    ``weights`` (n_samples,): :func:`~pipeline.core.motion.functional_pca.quadrature_weights` of
    ``basis.t_norm``, if already computed.
    """
    c = np.asarray(curves, dtype=float)
    t = np.asarray(basis.t_norm, dtype=float)
    if c.ndim != 3 or c.shape[1:] != (t.size, N_JOINTS):
        raise ValueError(f"curves must have shape (n, {t.size}, 7) on the basis's grid, got {c.shape}")
    w = quadrature_weights(t) if weights is None else np.asarray(weights, dtype=float)
    q_bar = np.stack([time_average(c[:, :, j], w) for j in range(N_JOINTS)], axis=1)  # (n, 7)
    resid = c - q_bar[:, None, :] - basis.mean_rad.T[None]  # (n, n_samples, 7)
    alpha = np.einsum("nmj,jsm->njs", resid * w[None, :, None], basis.components)
    return score_vectors(q_bar, alpha)


def _shrunk_to_diagonal(cov: FloatArray, coef: float) -> FloatArray:
    return (1.0 - coef) * cov + coef * np.diag(np.diag(cov))


def _lw_coefficient(x: FloatArray) -> float:
    """Ledoit-Wolf shrinkage of the correlation of centred samples ``x`` (n, d) (columns standardised)."""
    sd = np.sqrt(np.mean(x**2, axis=0))
    if x.shape[0] < 2:
        return 1.0
    return float(ledoit_wolf_shrinkage(x / np.where(sd > 0, sd, 1.0), assume_centered=True))


@dataclass(frozen=True)
class PersonCovariances:
    """The hierarchical model of the training scores (module docstring, ``fpca_map_personal``).

    Attributes
    ----------
    mean : array, shape (d,)
        ``mu``, the training trials' mean score vector.
    between : array, shape (d, d)
        ``Sigma_b``, the person offset's covariance (positive semi-definite, shrunk).
    within : array, shape (d, d)
        ``Sigma_w``, the covariance of a repetition about its person's mean (positive definite, shrunk).
    n_people, n_trials : int
    shrinkage_between, shrinkage_within : float
        The coefficients applied to ``Sigma_b`` and ``Sigma_w``.
    """

    mean: FloatArray
    between: FloatArray
    within: FloatArray
    n_people: int
    n_trials: int
    shrinkage_between: float
    shrinkage_within: float


def fit_person_covariances(z: FloatArray, person: np.ndarray, shrinkage: float | None = None, *,
                           between_scale: float = 1.0, min_eig_rel: float = 1e-10) -> PersonCovariances:
    """``mu``, ``Sigma_b`` and ``Sigma_w`` of training score vectors ``z`` (n, d) of people ``person`` (n,).

    The estimators of the module docstring; ``shrinkage`` in [0, 1] fixes both coefficients, None
    estimates each by Ledoit-Wolf; the shrunk ``Sigma_b`` is then multiplied by ``between_scale``
    (>= 0; ``evaluate.personal_between_scale``). ``Sigma_w`` gets ``min_eig_rel`` times its largest
    eigenvalue on the diagonal if it is singular. Needs at least two people and one person with two
    trials.
    """
    z = np.asarray(z, dtype=float)
    person = np.asarray(person)
    if z.ndim != 2 or person.shape != (z.shape[0],):
        raise ValueError(f"scores (n, d) and people (n,) disagree: {z.shape}, {person.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError("training scores have non-finite values")
    people, idx, n_p = np.unique(person, return_inverse=True, return_counts=True)
    n, n_people = z.shape[0], people.size
    if n_people < 2:
        raise ValueError(f"a between-person covariance needs at least two training people, got {n_people}")
    if not (np.isfinite(between_scale) and between_scale >= 0.0):
        raise ValueError(f"between_scale must be a finite number >= 0, got {between_scale}")
    if n - n_people < 1:
        raise ValueError("no training person has two repetitions: the within-person covariance is undefined")
    means = np.zeros((n_people, z.shape[1]))
    np.add.at(means, idx, z)
    means /= n_p[:, None]
    resid = z - means[idx]
    within = resid.T @ resid / (n - n_people)
    dev = means - means.mean(axis=0)
    between = dev.T @ dev / (n_people - 1) - np.mean(1.0 / n_p) * within
    eig, vec = np.linalg.eigh((between + between.T) / 2.0)
    between = (vec * np.clip(eig, 0.0, None)) @ vec.T
    lam_w = _lw_coefficient(resid[n_p[idx] > 1]) if shrinkage is None else float(shrinkage)
    lam_b = _lw_coefficient(dev) if shrinkage is None else float(shrinkage)
    within = _shrunk_to_diagonal(within, lam_w)
    between = float(between_scale) * _shrunk_to_diagonal(between, lam_b)
    eig_w = np.linalg.eigvalsh(within)
    top = max(float(eig_w[-1]), 1e-300)
    if eig_w[0] < min_eig_rel * top:
        within = within + (min_eig_rel * top - min(float(eig_w[0]), 0.0)) * np.eye(within.shape[0])
    return PersonCovariances(z.mean(axis=0), between, within, int(n_people), int(n), lam_b, lam_w)


def personal_prior(model: PersonCovariances, own: FloatArray) -> ScorePrior:
    """The prior of a new repetition by a person whose other repetitions scored ``own`` (k, d) (module docstring).

    ``N(mu + E[b | own], Sigma_w + Cov[b | own])`` as a :class:`ScorePrior` (its ``shrinkage`` is
    ``Sigma_w``'s, ``n_trials`` the training trials).
    """
    own = np.atleast_2d(np.asarray(own, dtype=float))
    d = model.mean.size
    if own.shape[1] != d or own.shape[0] < 1:
        raise ValueError(f"own scores must have shape (k >= 1, {d}), got {own.shape}")
    k = own.shape[0]
    sb = model.between
    # G = Sigma_b (Sigma_b + Sigma_w / k)^-1 without inverting Sigma_b (it may be singular, even 0).
    if not np.all(np.isfinite(own)):
        raise ValueError("own repetitions' scores have non-finite values")
    chol = scipy.linalg.cho_factor(sb + model.within / k, check_finite=False)
    gain = scipy.linalg.cho_solve(chol, sb, check_finite=False).T  # Sigma_b symmetric: (M^-1 Sigma_b)^T = Sigma_b M^-1
    mean = model.mean + gain @ (own.mean(axis=0) - model.mean)
    post = sb - gain @ sb
    cov = model.within + (post + post.T) / 2.0
    return ScorePrior(mean=mean, cov=cov, n_components=d // N_JOINTS - 1, shrinkage=model.shrinkage_within,
                      ridge=0.0, n_trials=model.n_trials)


@dataclass
class PersonalFpca:
    """``fpca_map_personal`` of one training group: the hierarchical model, the basis and the population map.

    :meth:`for_person` gives the :class:`FpcaMap` of one person from their own repetitions.
    """

    covariances: PersonCovariances
    basis: FunctionalBasis
    population: FpcaMap

    def __post_init__(self) -> None:
        self._weights = quadrature_weights(np.asarray(self.basis.t_norm, dtype=float))  # once: O(n_samples^2)

    def for_person(self, own_curves: FloatArray) -> FpcaMap:
        """The person's map from their own repetitions on the basis grid ``own_curves`` (k, n_samples, 7) rad."""
        own = project_scores(self.basis, own_curves, self._weights)
        return self.population.with_prior(personal_prior(self.covariances, own))


# --------------------------------------------------------------------------- promp


def resample_segment(time_s: FloatArray, q: FloatArray, n_steps: int) -> FloatArray:
    """A segment (n,) s, (n, 7) rad linearly resampled at ``n_steps`` points of normalised time -> (n_steps, 7)."""
    return resample_at(time_s, q, np.linspace(0.0, 1.0, n_steps))


def promp_weights(segments: Sequence[tuple[FloatArray, FloatArray]], *, n_weights_per_dim: int = 10, n_steps: int = 100,
                  regression_ridge: float = 1e-8) -> FloatArray:
    """One ProMP weight vector per segment (:meth:`ProMP.weights`, the library's ridge regression).

    Parameters
    ----------
    segments : sequence of (time_s (n,), q (n, 7))
        Point-to-point segments (s, rad), each resampled at ``n_steps`` points of normalised time.

    Returns
    -------
    weights : array, shape (n_segments, 7 n_weights_per_dim)
        Joint-major (the library's order: a block of ``n_weights_per_dim`` per joint).

    A segment's weights do not depend on which others it is learnt with, so
    the evaluation computes them once per segment, not once per fold. All
    segments share the grid, so the regression matrix of :meth:`ProMP.weights`,
    ``(Phi^T Phi + lmbda I)^+ Phi^T`` with ``Phi`` the library's activations
    (``ProMP._rbfs_nd_sequence``, the version pinned in ``pyproject.toml``),
    is formed once and applied to every segment in one product: the same
    numbers as one :meth:`ProMP.weights` call per segment (a test checks it),
    without a pseudo-inverse per segment.
    """
    promp = ProMP(n_dims=N_JOINTS, n_weights_per_dim=n_weights_per_dim)
    grid = np.linspace(0.0, 1.0, n_steps)
    phi = promp._rbfs_nd_sequence(grid.copy()).T  # (7 n_steps, 7 n_weights); the library scales T in place
    regression = np.linalg.pinv(phi.T @ phi + regression_ridge * np.eye(phi.shape[1])) @ phi.T
    # ProMP.weights regresses Y.T.ravel(): joint-major samples.
    y = np.stack([resample_segment(t, q, n_steps).T.ravel() for t, q in segments])  # (n, 7 n_steps)
    return y @ regression.T


@dataclass
class ProMPMethod:
    """``promp``: a ProMP learned from training segments, conditioned on start and goal.

    Parameters
    ----------
    weights : array, shape (n_segments, 7 n_weights_per_dim)
        The training segments' weights (:func:`promp_weights`); at least two segments.
    n_weights_per_dim : int
        Radial basis functions per joint.
    noise_std_rad : float
        Standard deviation of the conditioning observation (rad): the
        endpoints are met to about this accuracy.
    weight_ridge : float
        Added to the diagonal of the weight covariance (few segments give a
        singular sample covariance).
    covariance : str
        ``per_joint`` (block-diagonal: joints independent, each with its
        sample covariance) or ``full`` (Ledoit-Wolf shrunk, across joints).
        With fewer training segments than the ``7 n_weights_per_dim``
        weights, the full cross-joint covariance is estimated from a
        rank-deficient sample; conditioning on both poses through the
        estimated cross-joint terms then moves each joint by the others'
        endpoint errors, and the motion swings between its ends; hence the
        ``per_joint`` default.
    """

    weights: FloatArray
    n_weights_per_dim: int = 10
    noise_std_rad: float = 1e-4
    weight_ridge: float = 1e-8
    covariance: str = "per_joint"
    name: str = field(default="promp", init=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=float)
        if w.ndim != 2 or w.shape[1] != N_JOINTS * self.n_weights_per_dim:
            raise ValueError(f"weights must have shape (n, {N_JOINTS * self.n_weights_per_dim}), got {w.shape}")
        if w.shape[0] < 2:
            raise ValueError(f"a ProMP needs at least two training segments, got {w.shape[0]}")
        if not self.noise_std_rad > 0:
            raise ValueError(f"noise_std_rad must be positive, got {self.noise_std_rad}")
        if self.covariance not in ("per_joint", "full"):
            raise ValueError(f"ProMP covariance must be per_joint or full, got {self.covariance!r}")
        if self.covariance == "full":
            mean, cov, _ = shrunk_covariance(w)
        else:  # joint-major weights: one block of n_weights_per_dim per joint
            mean = w.mean(axis=0)
            block = np.kron(np.eye(N_JOINTS), np.ones((self.n_weights_per_dim, self.n_weights_per_dim)))
            cov = np.cov(w, rowvar=False) * block
        promp = ProMP(n_dims=N_JOINTS, n_weights_per_dim=self.n_weights_per_dim)
        self.promp = promp.from_weight_distribution(mean, cov + self.weight_ridge * np.eye(w.shape[1]))
        self._y_cov = self.noise_std_rad**2 * np.eye(N_JOINTS)

    @classmethod
    def from_segments(cls, segments: Sequence[tuple[FloatArray, FloatArray]], *, n_steps: int = 100,
                      regression_ridge: float = 1e-8, **kwargs) -> ProMPMethod:
        """Learn from segments ``(time_s (n,), q (n, 7))`` (s, rad): :func:`promp_weights`, then the Gaussian."""
        n_w = kwargs.get("n_weights_per_dim", 10)
        if len(segments) < 2:
            raise ValueError(f"a ProMP needs at least two training segments, got {len(segments)}")
        return cls(promp_weights(segments, n_weights_per_dim=n_w, n_steps=n_steps, regression_ridge=regression_ridge),
                   **kwargs)

    def condition(self, q0: FloatArray, q1: FloatArray) -> ProMP:
        """The ProMP conditioned on ``q(0) = q0`` then ``q(1) = q1`` (normalised time, ``t_max = 1``)."""
        q0, q1 = _poses(q0, q1)
        cond = self.promp.condition_position(q0, y_cov=self._y_cov, t=0.0, t_max=1.0)
        return cond.condition_position(q1, y_cov=self._y_cov, t=1.0, t_max=1.0)

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """The conditioned mean at ``time_s`` (m,) s -> (m, 7) rad."""
        u = _normalised_time(duration_s, time_s)
        # mean_trajectory rescales its times so that their maximum is 1: append u = 1 and drop it.
        q = self.condition(q0, q1).mean_trajectory(np.append(u, 1.0))
        return q[:-1]


# --------------------------------------------------------------------------- dmp


@dataclass
class DMPMethod:
    """``dmp``: a discrete DMP per joint imitated from the training mean, run from start to goal (module docstring).

    Parameters
    ----------
    mean_curve : array, shape (n_steps, 7)
        The training segments' mean on ``n_steps`` points of normalised time ``[0, 1]`` (rad).
    n_weights_per_dim : int
        Radial basis functions of the forcing term per joint.
    alpha_y : float
        Spring-damper gain; ``beta_y = alpha_y / 4`` (critically damped).
    smooth_scaling : bool
        The goal-change term of Pastor et al. 2009.
    regularization : float
        Ridge coefficient of the forcing term's regression.
    """

    mean_curve: FloatArray
    n_weights_per_dim: int = 10
    alpha_y: float = 25.0
    smooth_scaling: bool = False
    regularization: float = 0.0
    name: str = field(default="dmp", init=False)

    def __post_init__(self) -> None:
        y = np.asarray(self.mean_curve, dtype=float)
        if y.ndim != 2 or y.shape[1] != N_JOINTS or y.shape[0] < 3:
            raise ValueError(f"the DMP's demonstration must have shape (n >= 3, 7), got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError("the DMP's demonstration has non-finite values")
        if not self.alpha_y > 0:
            raise ValueError(f"alpha_y must be positive, got {self.alpha_y}")
        n = y.shape[0]
        self.dmp = DMP(n_dims=N_JOINTS, execution_time=1.0, dt=1.0 / (n - 1), n_weights_per_dim=self.n_weights_per_dim,
                       smooth_scaling=self.smooth_scaling, alpha_y=self.alpha_y, beta_y=self.alpha_y / 4.0)
        self.dmp.imitate(np.linspace(0.0, 1.0, n), y, regularization_coefficient=self.regularization)
        zero, one = np.zeros(N_JOINTS), np.ones(N_JOINTS)
        self._u, free = self._roll_out(zero, zero)
        self._free = free  # F(u) (n, 7): start and goal 0, the forcing term alone
        self._from_start = self._roll_out(one, zero)[1] - free  # a(u) (n, 7)
        self._to_goal = self._roll_out(zero, one)[1] - free  # b(u) (n, 7)

    def _roll_out(self, q0: FloatArray, q1: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The library's roll-out over normalised time [0, 1]: times (n,) and positions (n, 7)."""
        self.dmp.configure(start_y=q0, goal_y=q1)
        u, y = self.dmp.open_loop()
        u = np.asarray(u, dtype=float)
        # np.arange may add one step past u = 1 by rounding: the model ends at u = 1.
        inside = u <= 1.0 + 1e-9
        return np.clip(u[inside], 0.0, 1.0), np.asarray(y, dtype=float)[inside]

    @classmethod
    def from_curves(cls, curves: FloatArray, **kwargs) -> DMPMethod:
        """Learn from segments on normalised time ``curves`` (n, n_steps, 7) rad (at least one): their mean."""
        c = np.asarray(curves, dtype=float)
        if c.ndim != 3 or c.shape[0] < 1:
            raise ValueError(f"a DMP needs at least one training segment (n, n_steps, 7), got {c.shape}")
        return cls(c.mean(axis=0), **kwargs)

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """The DMP from ``q0`` to ``q1`` with execution time ``duration_s``, at ``time_s`` (m,) s -> (m, 7) rad.

        ``F + a q0 + b q1`` on the roll-outs' ``n_steps`` points of normalised time (module
        docstring), interpolated linearly at ``time_s / duration_s``.
        """
        q0, q1 = _poses(q0, q1)
        u = _normalised_time(duration_s, time_s)
        y = self._free + self._from_start * q0 + self._to_goal * q1
        return interpolate_rows(u, self._u, y)


def interpolate_rows(u: FloatArray, grid: FloatArray, y: FloatArray) -> FloatArray:
    """Linear interpolation of the rows of ``y`` (n, d) given at the increasing ``grid`` (n,) at ``u`` (m,) -> (m, d).

    ``np.interp`` of every column, with the interval search done once for all; ``u`` outside the
    grid holds the end values.
    """
    grid = np.asarray(grid, dtype=float)
    u = np.clip(np.asarray(u, dtype=float), grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, u, side="right") - 1, 0, grid.size - 2)
    w = ((u - grid[i]) / (grid[i + 1] - grid[i]))[:, None]
    return (1.0 - w) * y[i] + w * y[i + 1]


# --------------------------------------------------------------------------- human floors


def resample_at(time_s: FloatArray, q: FloatArray, u: FloatArray) -> FloatArray:
    """A segment (n,) s, (n, 7) rad resampled linearly at normalised times ``u`` (m,) in [0, 1] -> (m, 7) rad."""
    t = np.asarray(time_s, dtype=float)
    q = np.asarray(q, dtype=float)
    v = (t - t[0]) / (t[-1] - t[0])
    return np.stack([np.interp(u, v, q[:, j]) for j in range(q.shape[1])], axis=1)


def endpoint_corrected(u: FloatArray, r: FloatArray, r_start: FloatArray, r_goal: FloatArray, q0: FloatArray,
                       q1: FloatArray) -> FloatArray:
    """``r(u) + (1 - u) (q0 - r(0)) + u (q1 - r(1))``, shape (m, 7) rad.

    The linear blend that moves a human template onto the start ``q0`` (7,) and goal ``q1`` (7,) rad
    while keeping its shape. ``r`` (m, 7) rad: the template at normalised times ``u`` (m,) in [0, 1];
    ``r_start``, ``r_goal`` (7,): the template at ``u = 0`` and ``u = 1``. Where ``u`` is 0 or 1 the
    result is ``q0`` or ``q1`` to rounding.
    """
    u = np.asarray(u, dtype=float)
    r = np.asarray(r, dtype=float)
    if u.ndim != 1 or r.shape != (u.size, N_JOINTS):
        raise ValueError(f"endpoint correction needs u (m,) and r (m, 7), got {u.shape} and {r.shape}")
    q0, q1 = _poses(q0, q1)
    r_start, r_goal = _poses(r_start, r_goal)
    return r + np.outer(1.0 - u, q0 - r_start) + np.outer(u, q1 - r_goal)


@dataclass(frozen=True)
class BlendedTemplate:
    """A human segment time-normalised onto the scored segment and endpoint-corrected (module docstring).

    Parameters
    ----------
    time_s : array, shape (n,)
        The template's sample times (s), or any increasing grid (normalised time ``[0, 1]`` for a mean).
    q : array, shape (n, 7)
        Its joint angles (rad).
    """

    time_s: FloatArray
    q: FloatArray
    name: str = "human_template"

    def generate(self, q0: FloatArray, q1: FloatArray, duration_s: float, time_s: FloatArray) -> FloatArray:
        """The template at the scored segment's ``u = time_s / duration_s``, blended onto ``q0``, ``q1`` (m, 7) rad."""
        u = _normalised_time(duration_s, time_s)
        q = np.asarray(self.q, dtype=float)
        return endpoint_corrected(u, resample_at(self.time_s, q, u), q[0], q[-1], q0, q1)


def build_method(name: str, **kwargs) -> MotionMethod:
    """The method called ``name``: ``min_jerk`` and ``linear`` take no arguments, ``fpca_map`` those of
    :class:`FpcaMap`, ``promp`` those of :meth:`ProMPMethod.from_segments`, ``dmp`` those of
    :meth:`DMPMethod.from_curves`; an unknown name is a :class:`ValueError`."""
    check_method_name(name)
    if name == "min_jerk":
        return MinimumJerk(**kwargs)
    if name == "linear":
        return Linear(**kwargs)
    if name == "fpca_map":
        return FpcaMap(**kwargs)
    if name == "dmp":
        return DMPMethod.from_curves(**kwargs)
    return ProMPMethod.from_segments(**kwargs)
