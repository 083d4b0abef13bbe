"""Motion generators: endpoints, shapes, the fpca_map conditioning and the paper's closed form, ProMP."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.motion.trajectory import BasisInterpolant, Trajectory
from pipeline.stages.evaluate.methods import (
    METHOD_NAMES,
    FpcaMap,
    Linear,
    MinimumJerk,
    ProMPMethod,
    build_method,
    check_method_name,
    fit_score_prior,
    score_vectors,
    shrunk_covariance,
)
from pipeline.stages.plan.free_motion import closed_form
from tests.stages.evaluate.conftest import Q0, Q1

T = np.linspace(0.0, 1.3, 131)


def test_names_are_stable_and_unknown_names_error() -> None:
    assert METHOD_NAMES == ("min_jerk", "linear", "fpca_map", "promp", "dmp")
    assert MinimumJerk().name == "min_jerk" and Linear().name == "linear"
    assert build_method("linear").name == "linear"
    with pytest.raises(ValueError, match="unknown motion method 'chomp'"):
        check_method_name("chomp")
    with pytest.raises(ValueError, match="unknown motion method"):
        build_method("minjerk")


@pytest.mark.parametrize("method", [MinimumJerk(), Linear()])
def test_baselines_meet_start_and_goal(method) -> None:
    q = method.generate(Q0, Q1, 1.3, T)
    assert q.shape == (T.size, 7)
    np.testing.assert_allclose(q[0], Q0, atol=1e-12)
    np.testing.assert_allclose(q[-1], Q1, atol=1e-12)
    np.testing.assert_allclose(method.generate(Q0, Q1, 1.3, [-1.0, 5.0]), [Q0, Q1], atol=1e-12)  # clipped


def test_min_jerk_and_linear_profiles() -> None:
    q = MinimumJerk().generate(Q0, Q1, 2.0, [0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(q[2], 0.5 * (Q0 + Q1), atol=1e-12)  # h(1/2) = 1/2
    np.testing.assert_allclose(q[1], Q0 + (Q1 - Q0) * (10 / 64 - 15 / 256 + 6 / 1024), atol=1e-12)
    v = np.gradient(MinimumJerk().generate(Q0, Q1, 1.3, T), T, axis=0)
    assert np.abs(v[[0, -1]]).max() < 1e-3  # rest at both ends (one-sided difference)
    np.testing.assert_allclose(Linear().generate(Q0, Q1, 2.0, [0.5]), [Q0 + 0.25 * (Q1 - Q0)], atol=1e-12)


@pytest.mark.parametrize("window", [(0.0, 1.0), (0.1, 0.8)])
@pytest.mark.parametrize("s", [1, 2, 4])
def test_fpca_map_meets_start_and_goal(basis_values, scores, window, s) -> None:
    method = FpcaMap(fit_score_prior(*scores, n_components=s), basis_values, window)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q0, q1 = Q0 + rng.normal(0, 0.3, 7), Q1 + rng.normal(0, 0.3, 7)
        q = method.generate(q0, q1, 1.3, T)
        assert q.shape == (T.size, 7)
        assert np.abs(q[0] - q0).max() < 1e-9 and np.abs(q[-1] - q1).max() < 1e-9


def test_fpca_map_with_one_component_is_the_closed_form(basis, basis_values, scores) -> None:
    """With (q_bar, alpha_1) per joint the two conditions fix z: the prior drops out (eq. 15-16)."""
    method = FpcaMap(fit_score_prior(*scores, n_components=1), basis_values)
    ends = basis_values(np.array([0.0, 1.0]))
    free = closed_form(Q0, Q1, ends[:, :, 0], ends[:, :, 1], min_delta=1e-6)
    z = method.scores(Q0, Q1)
    np.testing.assert_allclose(z[:, 0], free.q_bar, atol=1e-12)
    np.testing.assert_allclose(z[:, 1:], free.alpha, atol=1e-12)
    plan = Trajectory(BasisInterpolant.from_basis(basis, warp="linear"), free.q_bar, free.alpha, 1.3)
    np.testing.assert_allclose(method.generate(Q0, Q1, 1.3, T), plan.positions(T), atol=1e-12)


def test_fpca_map_window_is_the_plan_window(basis, basis_values, scores) -> None:
    window = (0.1, 0.8)
    method = FpcaMap(fit_score_prior(*scores, n_components=1), basis_values, window)
    interp = BasisInterpolant.from_basis(basis, window, warp="linear")
    ends = interp.evaluate(np.array([0.0, 1.0]))
    free = closed_form(Q0, Q1, ends[:, :, 0], ends[:, :, 1], min_delta=1e-6)
    plan = Trajectory(interp, free.q_bar, free.alpha, 1.3)
    np.testing.assert_allclose(method.generate(Q0, Q1, 1.3, T), plan.positions(T), atol=1e-12)


def test_fpca_map_returns_the_prior_mean_when_it_meets_the_poses(basis_values, scores) -> None:
    prior = fit_score_prior(*scores, n_components=3)
    method = FpcaMap(prior, basis_values)
    z = prior.mean.reshape(7, 4)
    ends = basis_values(np.array([0.0, 1.0]))[:, :4]
    q0 = z[:, 0] + ends[:, 0, 0] + np.einsum("jk,jk->j", z[:, 1:], ends[:, 1:, 0])
    q1 = z[:, 0] + ends[:, 0, 1] + np.einsum("jk,jk->j", z[:, 1:], ends[:, 1:, 1])
    np.testing.assert_allclose(method.scores(q0, q1), z, atol=1e-10)


def test_fpca_map_is_the_constrained_mahalanobis_minimum(basis_values, scores) -> None:
    """Any other z meeting the poses (z* + a null-space step of A) is less probable."""
    prior = fit_score_prior(*scores, n_components=2)
    method = FpcaMap(prior, basis_values)
    z = method.scores(Q0, Q1).ravel()
    prec = np.linalg.inv(prior.cov)
    null = np.linalg.svd(method._A)[2][14:].T  # (d, d - 14)
    m0 = (z - prior.mean) @ prec @ (z - prior.mean)
    rng = np.random.default_rng(4)
    for _ in range(5):
        zz = z + null @ rng.normal(0, 0.1, null.shape[1])
        np.testing.assert_allclose(method._A @ zz, method._A @ z, atol=1e-9)
        assert (zz - prior.mean) @ prec @ (zz - prior.mean) > m0


def test_score_prior_layout_and_shrinkage(scores) -> None:
    q_bar, alpha = scores
    z = score_vectors(q_bar, alpha, 2)
    assert z.shape == (300, 21)
    np.testing.assert_array_equal(z.reshape(300, 7, 3)[:, :, 0], q_bar)
    np.testing.assert_array_equal(z.reshape(300, 7, 3)[:, :, 1:], alpha[:, :, :2])
    prior = fit_score_prior(q_bar, alpha, 2)
    assert prior.n_components == 2 and not prior.regularised and 0 <= prior.shrinkage <= 1
    np.testing.assert_allclose(prior.mean, z.mean(axis=0))


def test_singular_covariance_is_regularised_and_reported(basis_values) -> None:
    """Two trials symmetric about their mean: Ledoit-Wolf's shrinkage estimate is 0 and the covariance rank 1."""
    rng = np.random.default_rng(5)
    c, x = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    z = np.stack([c + x, c - x])
    prior = fit_score_prior(z[:, :, 0], z[:, :, 1:])
    assert prior.regularised and prior.ridge > 0 and prior.shrinkage == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.eigvalsh(prior.cov)[0] > 0
    q = FpcaMap(prior, basis_values).generate(Q0, Q1, 1.0, np.linspace(0, 1, 11))
    assert np.abs(q[0] - Q0).max() < 1e-9 and np.abs(q[-1] - Q1).max() < 1e-9


def test_fpca_map_errors(basis_values, scores) -> None:
    with pytest.raises(ValueError, match="at least two training trials"):
        fit_score_prior(scores[0][:1], scores[1][:1])

    def stuck(u):  # joint 3's components do not move between the window's ends
        g = basis_values(u).copy()
        g[2, 1:] = 0.5
        return g

    with pytest.raises(ValueError, match=r"joints \[3\]"):
        FpcaMap(fit_score_prior(*scores, n_components=2), stuck)
    with pytest.raises(ValueError, match="window"):
        FpcaMap(fit_score_prior(*scores), basis_values, (0.5, 0.5))


def test_promp_meets_its_endpoints_within_its_noise(segments) -> None:
    method = ProMPMethod.from_segments(segments, noise_std_rad=1e-4)
    assert method.name == "promp"
    t = T.copy()
    q = method.generate(Q0, Q1, 1.3, t)
    np.testing.assert_array_equal(t, T)  # the library normalises its time arrays in place: not ours
    assert q.shape == (T.size, 7)
    assert np.abs(q[0] - Q0).max() < 1e-4 and np.abs(q[-1] - Q1).max() < 1e-4
    loose = ProMPMethod.from_segments(segments, noise_std_rad=0.05).generate(Q0 + 0.2, Q1 - 0.2, 1.3, T)
    assert np.abs(loose[0] - Q0 - 0.2).max() > 1e-4  # a looser setting leaves a visible error
    with pytest.raises(ValueError, match="at least two"):
        ProMPMethod.from_segments(segments[:1])


def test_a_fixed_shrinkage_runs_from_the_sample_covariance_to_the_sample_variances() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(40, 5)) @ rng.normal(size=(5, 5)) + rng.normal(size=5)
    sample = np.cov(x, rowvar=False, bias=True)
    _, none, coef = shrunk_covariance(x, 0.0)
    np.testing.assert_allclose(none, sample, rtol=1e-10, atol=1e-12)
    _, full, _ = shrunk_covariance(x, 1.0)
    np.testing.assert_allclose(full, np.diag(np.diag(sample)), rtol=1e-10, atol=1e-12)
    _, half, coef = shrunk_covariance(x, 0.5)
    assert coef == 0.5
    np.testing.assert_allclose(half, 0.5 * sample + 0.5 * np.diag(np.diag(sample)), rtol=1e-10, atol=1e-12)
