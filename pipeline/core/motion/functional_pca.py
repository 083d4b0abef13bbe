"""Per-joint functional principal component analysis (paper eq. 5-8), scikit-fda.

For each joint separately (the paper's Hadamard product in eq. 5 means every
joint has its own components and weights), a normalised trajectory
:math:`q_j(t)`, :math:`t \\in [0, 1]`, is written

.. math::
    q_j(t) = \\bar q_j + S_0(t) + \\sum_{i=1}^{s_{max}} \\alpha_{j,i} S_i(t),

with

* :math:`\\bar q_j = \\int_0^1 q_j(t)\\,dt`, the trial's time-averaged posture
  (eq. 6). The paper writes :math:`\\int_0^{t_{fin}} q\\,d\\tau` without the
  factor :math:`1/t_{fin}`; that is not a posture (it has units rad s and
  grows with duration), so the mean over time is used. On normalised time
  [0, 1] the integral and the mean coincide.
* :math:`S_0`, the mean over trials of the centred trajectories
  :math:`q_j - \\bar q_j`;
* :math:`S_1, S_2, \\dots` the eigenfunctions of the covariance of
  :math:`q_j - \\bar q_j - S_0`, found by :class:`skfda.preprocessing.dim_reduction.FPCA`
  (eq. 7-8 maximise the variance of the projections; the paper prints "min",
  which would select the least-variance directions: a typo, since the text says
  they "maximize the explained variance"). They have unit L2 norm on [0, 1]
  and are mutually orthogonal;
* :math:`\\alpha_{j,i} = \\langle q_j - \\bar q_j - S_0, S_i \\rangle` the scores.

Inner products on the grid use the quadrature weights scikit-fda uses in its
grid FPCA (Simpson's rule on the grid, :func:`quadrature_weights`), so the
grid components scikit-fda returns are orthonormal in exactly this inner
product (a test checks it). The same weights give :math:`\\bar q_j`, so the
centred curves integrate to zero and the components are orthogonal to
constants.

Representations (``fpca.representation``): ``grid`` (the samples
themselves) or ``bspline`` (a cubic B-spline fit with ``n_basis``
functions). A roughness penalty (``fpca.smoothing``: weight of the integrated
squared second derivative) may be added to either. A penalised eigenproblem
gives components orthonormal in the *penalised* inner product, and B-spline
components evaluated on the grid are orthonormal only up to quadrature error;
in both cases the components are re-orthonormalised on the grid (Cholesky,
i.e. Gram-Schmidt in order, which keeps the first component's direction), so
eq. 8's constraints hold exactly for the basis the planner reads. Scores and
explained-variance ratios are then computed from those grid components:
``ratio_i = var(alpha_i) / total variance of q - q_bar - S_0``. For the
unpenalised grid representation this is exactly scikit-fda's
``explained_variance_ratio_`` (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.integrate

from pipeline.config.fpca import FpcaConfig, Representation
from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.vocabulary.types import FloatArray


def quadrature_weights(t: FloatArray) -> FloatArray:
    """Simpson quadrature weights on the grid ``t`` (as scikit-fda's grid FPCA).

    ``w @ f(t)`` approximates :math:`\\int f`. Shape (n,).
    """
    weights: FloatArray = scipy.integrate.simpson(y=np.eye(t.size), x=t)
    return weights


def time_average(curves: FloatArray, weights: FloatArray) -> FloatArray:
    """Eq. 6: time average of each curve on [0, 1] (``curves`` (..., n) -> (...))."""
    average: FloatArray = curves @ weights / weights.sum()
    return average


@dataclass(frozen=True)
class JointFpca:
    """fPCA of one joint.

    Attributes
    ----------
    q_bar : array, shape (n_trials,)
        Eq. 6 time-averaged posture of each trial (rad).
    mean : array, shape (n_samples,)
        :math:`S_0` on the grid (rad).
    components : array, shape (s_max, n_samples)
        :math:`S_1..S_{smax}` on the grid, orthonormal in the quadrature inner
        product (units 1/sqrt(normalised time)).
    scores : array, shape (n_trials, s_max)
        :math:`\\alpha` (rad sqrt(normalised time)).
    explained_variance_ratio : array, shape (s_max,)
    explained_variance : array, shape (s_max,)
        Variance of each score (rad^2), ddof = 1.
    total_variance : float
        Total variance of the centred curves (rad^2), ddof = 1.
    """

    q_bar: FloatArray
    mean: FloatArray
    components: FloatArray
    scores: FloatArray
    explained_variance_ratio: FloatArray
    explained_variance: FloatArray
    total_variance: float


def orthonormalize(components: FloatArray, weights: FloatArray) -> FloatArray:
    """Gram-Schmidt (in order) of ``components`` (k, n) in the weighted inner product."""
    gram = (components * weights) @ components.T
    chol = np.linalg.cholesky(gram)
    return np.linalg.solve(chol, components)


def fix_signs(components: FloatArray) -> FloatArray:
    """Deterministic signs: each component's largest-magnitude sample is positive."""
    peak = components[np.arange(components.shape[0]), np.argmax(np.abs(components), axis=1)]
    return components * np.where(peak < 0, -1.0, 1.0)[:, None]


def fit_joint_fpca(t_norm: FloatArray, curves: FloatArray, settings: FpcaConfig) -> JointFpca:
    """Eq. 5-8 for one joint with scikit-fda's FPCA.

    Parameters
    ----------
    t_norm : array, shape (n_samples,)
        Normalised time grid on [0, 1].
    curves : array, shape (n_trials, n_samples)
        Normalised trajectories of one joint (rad).
    settings : FpcaConfig
        ``n_components`` (:math:`s_{max}`; must be smaller than the number of
        trials: the centred curves span at most ``n_trials - 1``
        directions), ``representation``, ``n_basis`` (B-spline basis size,
        ``bspline`` only) and ``smoothing`` (roughness penalty weight, 0:
        none).

    Raises
    ------
    ValueError
        On too few trials, non-finite curves or an impossible component count.
    """
    import skfda
    from skfda.misc.operators import LinearDifferentialOperator
    from skfda.misc.regularization import L2Regularization
    from skfda.preprocessing.dim_reduction import FPCA
    from skfda.representation.basis import BSplineBasis

    n_components, n_basis, smoothing = settings.n_components, settings.n_basis, settings.smoothing
    try:
        representation = Representation(settings.representation)
    except ValueError:
        raise ValueError(f"representation must be one of {[r.value for r in Representation]}, "
                         f"got {settings.representation!r}") from None
    curves = np.asarray(curves, dtype=float)
    n_trials, n_samples = curves.shape
    if not np.all(np.isfinite(curves)):
        raise ValueError("curves contain non-finite values")
    if n_components < 1:
        raise ValueError(f"n_components must be >= 1, got {n_components}")
    if n_trials <= n_components:
        raise ValueError(
            f"{n_trials} trials cannot give {n_components} components: need more trials than components"
        )
    limit = n_samples - 1 if representation == Representation.grid else min(n_basis, n_samples) - 1
    if n_components > limit:
        raise ValueError(f"{n_components} components exceed what a {representation} of this size holds ({limit})")

    w = quadrature_weights(t_norm)
    q_bar = time_average(curves, w)
    centred = curves - q_bar[:, None]
    spread = centred - centred.mean(axis=0)
    if float(np.sum(spread**2 * w)) <= 1e-20 * max(1.0, float(np.sum(curves**2 * w))):
        raise ValueError("the curves do not vary across trials (zero variance): no principal component exists")
    fd = skfda.FDataGrid(centred, t_norm)
    regularization = (
        L2Regularization(LinearDifferentialOperator(2), regularization_parameter=smoothing) if smoothing > 0 else None
    )
    fpca = FPCA(n_components=n_components, regularization=regularization)
    if representation == Representation.grid:
        fpca.fit(fd)
        mean = fpca.mean_.data_matrix[0, :, 0]
        comps = fpca.components_.data_matrix[..., 0]
    else:
        basis = BSplineBasis(domain_range=(0.0, 1.0), n_basis=n_basis, order=4)
        fdb = fd.to_basis(basis)
        fpca.fit(fdb)
        mean = fpca.mean_(t_norm)[0, :, 0]
        comps = fpca.components_(t_norm)[..., 0]
    comps = fix_signs(orthonormalize(comps, w))
    residual = centred - mean[None, :]
    scores = (residual * w) @ comps.T
    total = float(np.sum((residual - residual.mean(axis=0)) ** 2 * w) / (n_trials - 1))
    var = scores.var(axis=0, ddof=1)
    ratio = var / total if total > 0 else np.zeros_like(var)
    return JointFpca(
        q_bar=q_bar,
        mean=mean,
        components=comps,
        scores=scores,
        explained_variance_ratio=ratio,
        explained_variance=var,
        total_variance=total,
    )


def reconstruct(fit: JointFpca, n_use: int | None = None) -> FloatArray:
    """Eq. 5 with the first ``n_use`` components: (n_trials, n_samples), rad."""
    k = fit.components.shape[0] if n_use is None else n_use
    return fit.q_bar[:, None] + fit.mean[None, :] + fit.scores[:, :k] @ fit.components[:k]


def fit_all_joints(t_norm: FloatArray, curves: FloatArray, settings: FpcaConfig) -> list[JointFpca]:
    """:func:`fit_joint_fpca` for each joint of ``curves`` (n_trials, n_samples, 7).

    Raises
    ------
    ValueError
        Naming the joint (``q1``..``q7``) whose fit failed.
    """
    fits = []
    for j in range(curves.shape[2]):
        try:
            fits.append(fit_joint_fpca(t_norm, curves[:, :, j], settings))
        except ValueError as exc:
            raise ValueError(f"joint q{j + 1}: {exc}") from exc
    return fits


def basis_and_scores(t_norm: FloatArray, fits: list[JointFpca]) -> tuple[FunctionalBasis, FloatArray, FloatArray]:
    """The per-joint fits (:func:`fit_all_joints`) as one basis and the trials' scores.

    Returns
    -------
    basis : FunctionalBasis
    q_bar : array, shape (n_trials, 7)
        Eq. 6 per trial and joint (rad).
    alpha : array, shape (n_trials, 7, s_max)
        Eq. 5's weights.
    """
    basis = FunctionalBasis(
        t_norm=np.asarray(t_norm, dtype=float),
        mean_rad=np.stack([f.mean for f in fits]),
        components=np.stack([f.components for f in fits]),
        explained_variance_ratio=np.stack([f.explained_variance_ratio for f in fits]),
    )
    return basis, np.stack([f.q_bar for f in fits], axis=1), np.stack([f.scores for f in fits], axis=1)


def variance_summary(evr: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean and spread over joints of each component's explained-variance ratio.

    Parameters
    ----------
    evr : array, shape (7, s_max)

    Returns
    -------
    mean, std, cumulative : arrays, shape (s_max,)
        Mean and standard deviation over joints, and the cumulative sum of
        the means (the paper's Fig. 4 line).
    """
    mean = evr.mean(axis=0)
    return mean, evr.std(axis=0), np.cumsum(mean)


def component_contributions(
    mean_rad: FloatArray, components: FloatArray, score_sd: FloatArray, q_bar_mean: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Mean trajectory and each component's signed contribution (Fig. 5).

    Parameters
    ----------
    mean_rad : array, shape (7, n_samples)
        ``S_0`` per joint (rad).
    components : array, shape (7, s_max, n_samples)
        ``S_1..S_smax`` per joint.
    score_sd : array, shape (7, s_max)
        Standard deviation of each component's scores (rad sqrt(t)).
    q_bar_mean : array, shape (7,)
        Mean over trials of the time-averaged posture (rad).

    Returns
    -------
    mean_traj : array, shape (7, n_samples)
        ``mean(q_bar) + S_0`` (rad).
    contribution : array, shape (7, s_max, n_samples)
        ``sd(alpha_i) * S_i`` (rad): one standard deviation of the component.
    """
    mean_traj = q_bar_mean[:, None] + mean_rad
    return mean_traj, score_sd[:, :, None] * components
