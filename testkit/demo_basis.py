"""A stand-in fPCA basis for tests and benchmarks (no dataset needed).

It is built the way the fPCA stage builds the real one (eq. 5-8), from
synthetic point-to-point curves instead of identified human motions: each
curve is a minimum-jerk transition ``10u^3 - 15u^4 + 6u^5`` of random
amplitude plus a few smooth random bumps ``sin(k pi u)``; per joint, the
per-curve time average (eq. 6) is removed, ``S_0`` is the mean of the
centred curves and ``S_1..S_smax`` are the principal components of the rest,
orthonormal in L2[0, 1] (trapezoid quadrature on the grid).
"""

from __future__ import annotations

import numpy as np

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.motion.records import FunctionalBasis


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk position profile on [0, 1] (0 to 1)."""
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def demo_basis(
    *, n_samples: int = 100, n_curves: int = 400, s_max: int = 6, seed: int = 0
) -> FunctionalBasis:
    """PCA of random smooth point-to-point curves: a basis with the fPCA stage's layout.

    Parameters
    ----------
    n_samples : int
        Grid size on [0, 1].
    n_curves : int
        Synthetic curves per joint.
    s_max : int
        Components kept.
    seed : int
        Seed of the curve generator (same seed, same basis).
    """
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, n_samples)
    w = np.full(n_samples, 1.0 / (n_samples - 1))  # trapezoid weights of L2[0, 1]
    w[[0, -1]] *= 0.5
    mean = np.empty((N_JOINTS, n_samples))
    comps = np.empty((N_JOINTS, s_max, n_samples))
    evr = np.empty((N_JOINTS, s_max))
    mj = minimum_jerk(u)
    ks = np.arange(1, 7)
    bumps = np.sin(np.pi * ks[:, None] * u[None, :])  # (6, n)
    for j in range(N_JOINTS):
        amp = rng.normal(0.0, 0.8, n_curves)
        # Mean transition per joint is non-zero, like the dataset's common reach pattern.
        amp += 0.3 * (j % 3 - 1)
        bump_w = rng.normal(0.0, 1.0, (n_curves, ks.size)) * (0.25 / ks)
        start = rng.normal(0.0, 0.5, n_curves)
        curves = start[:, None] + amp[:, None] * mj[None, :] + bump_w @ bumps
        centred = curves - (curves * w).sum(axis=1, keepdims=True)  # eq. (6) per curve
        mean[j] = centred.mean(axis=0)
        resid = centred - mean[j]
        sw = np.sqrt(w)
        cov = (resid * sw).T @ (resid * sw) / n_curves
        vals, vecs = np.linalg.eigh(cov)
        order = np.argsort(vals)[::-1]
        vals, vecs = vals[order], vecs[:, order]
        phi = vecs[:, :s_max].T / sw  # unit L2 norm
        # Sign convention: each component ends higher than it starts (or has a positive mean).
        sign = np.sign(phi[:, -1] - phi[:, 0] + 1e-12 * phi.sum(axis=1))
        comps[j] = phi * sign[:, None]
        evr[j] = vals[:s_max] / vals.sum()
    return FunctionalBasis(t_norm=u, mean_rad=mean, components=comps, explained_variance_ratio=evr)
