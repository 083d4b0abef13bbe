"""Per-joint fPCA (eq. 5-8): pipeline.core.motion.functional_pca against scikit-fda."""

from __future__ import annotations

import numpy as np
import pytest
import skfda
from numpy.testing import assert_allclose
from skfda.preprocessing.dim_reduction import FPCA

from pipeline.config import FpcaConfig
from pipeline.core.motion.functional_pca import (
    fit_all_joints,
    fit_joint_fpca,
    quadrature_weights,
    reconstruct,
    time_average,
)


@pytest.fixture
def curves(rng) -> tuple[np.ndarray, np.ndarray]:
    """40 smooth random curves on 100 samples (offset + 3 modes + noise)."""
    t = np.linspace(0, 1, 100)
    modes = np.stack([np.sin(np.pi * t), np.cos(2 * np.pi * t), t**2])
    x = (rng.normal(size=(40, 1)) + rng.normal(size=(40, 3)) * [1.0, 0.5, 0.2] @ modes
         + 0.01 * rng.normal(size=(40, 100)))
    return t, x


def test_scikit_fda_grid_components_are_orthonormal_with_simpson_weights(curves) -> None:
    """The check the module relies on: skfda's grid FPCA normalises with the grid's quadrature weights."""
    t, x = curves
    w = quadrature_weights(t)
    assert_allclose(w.sum(), 1.0)
    fit = FPCA(n_components=5).fit(skfda.FDataGrid(x, t))
    c = fit.components_.data_matrix[..., 0]
    assert_allclose((c * w) @ c.T, np.eye(5), atol=1e-10)
    # Plain sample means would not give unit norms (the end weights differ).
    assert np.max(np.abs((c @ c.T) / t.size - np.eye(5))) > 1e-4


def test_components_unit_norm_orthogonal_and_ratios_match_scikit_fda(curves) -> None:
    t, x = curves
    w = quadrature_weights(t)
    fit = fit_joint_fpca(t, x, FpcaConfig(n_components=6))
    assert_allclose((fit.components * w) @ fit.components.T, np.eye(6), atol=1e-10)
    assert_allclose(fit.q_bar, time_average(x, w))
    assert_allclose(fit.mean @ w, 0.0, atol=1e-12)  # S_0 of curves centred by their time average
    ref = FPCA(n_components=6).fit(skfda.FDataGrid(x - fit.q_bar[:, None], t))
    assert_allclose(fit.explained_variance_ratio, ref.explained_variance_ratio_, rtol=1e-9)
    assert np.all(np.diff(fit.explained_variance_ratio) <= 0)
    assert fit.explained_variance_ratio[:3].sum() > 0.99  # three modes and a little noise


def test_reconstruction_error_falls_to_rounding_with_all_components(curves) -> None:
    t, x = curves
    fit = fit_joint_fpca(t, x, FpcaConfig(n_components=x.shape[0] - 1))  # the centred curves span n - 1 directions
    errors = [np.max(np.abs(reconstruct(fit, k) - x)) for k in (0, 1, 3, 10, x.shape[0] - 1)]
    assert all(a >= b for a, b in zip(errors, errors[1:], strict=False))  # each error and the next
    assert errors[2] < 0.05 < errors[0]
    assert errors[-1] < 1e-12


@pytest.mark.parametrize("representation, smoothing", [("grid", 1e-6), ("bspline", 0.0), ("bspline", 1e-5)])
def test_penalised_and_bspline_components_are_orthonormal_on_the_grid(curves, representation, smoothing) -> None:
    t, x = curves
    w = quadrature_weights(t)
    fit = fit_joint_fpca(t, x, FpcaConfig(n_components=4, representation=representation, n_basis=15,
                                          smoothing=smoothing))
    assert_allclose((fit.components * w) @ fit.components.T, np.eye(4), atol=1e-10)
    assert np.all(fit.explained_variance_ratio >= 0) and fit.explained_variance_ratio.sum() <= 1 + 1e-12
    assert fit.explained_variance_ratio[:3].sum() > 0.98


def test_roughness_penalty_smooths_components(curves) -> None:
    t, x = curves
    rough = fit_joint_fpca(t, x, FpcaConfig(n_components=4)).components[3]
    smooth = fit_joint_fpca(t, x, FpcaConfig(n_components=4, smoothing=1e-3)).components[3]

    def curvature(c):
        return np.sum(np.diff(c, 2) ** 2)

    assert curvature(smooth) < 0.5 * curvature(rough)


def test_fewer_trials_than_components_is_refused(curves) -> None:
    t, x = curves
    with pytest.raises(ValueError, match="need more trials than components"):
        fit_joint_fpca(t, x[:8], FpcaConfig(n_components=8))
    bad = x.copy()
    bad[3, 10] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_joint_fpca(t, bad, FpcaConfig(n_components=3))
    still = np.repeat(x[:, :1], 7, axis=1)[:, :, None] * np.ones((1, 1, 100))  # (40, 7, 100): constant in time
    with pytest.raises(ValueError, match="joint q1: .*zero variance"):
        fit_all_joints(t, np.moveaxis(still, 1, 2), FpcaConfig(n_components=3))
