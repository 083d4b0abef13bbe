"""Eq. 1-2 calibration (pipeline.stages.calibrate.calibration) on synthetic subjects built from the core model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.markers.chain import MarkerChain
from pipeline.core.markers.models import NOMINAL_PARAMS, RigidSupportMarkerModel
from pipeline.stages.calibrate.calibration import calibrate_subject, choose_frames, verdict
from pipeline.stages.calibrate.diagnosis import bound_sentences
from testkit.arm_synthetic import LIMITS, make_trial, subject_params

DEVIATION = np.array([60, 60, 50, 50, 50, 40, 0.6, 20, 40, 0.6, 20, 40, 0.6, 20], dtype=float)


@pytest.fixture(scope="module")
def model() -> RigidSupportMarkerModel:
    return RigidSupportMarkerModel()


def subject_markers(model, seed: int, noise_mm: float, n_trials: int = 12, smooth_frames: int = 11):
    rng = np.random.default_rng(seed)
    params = subject_params(rng)
    trials = [make_trial(rng, model, params, (1, t, 1), n_frames=200, noise_mm=noise_mm, smooth_frames=smooth_frames)
              for t in range(1, n_trials + 1)]
    return params, np.concatenate([t.arm_chest_mm for t in trials])


def calibrate(model, y, **kw):
    return calibrate_subject(y, model, NOMINAL_PARAMS, DEVIATION, LIMITS[:, 0], LIMITS[:, 1], CalibrateConfig(**kw),
                             seed=0)


def test_noiseless_data_gives_the_true_parameters(model) -> None:
    params, y = subject_markers(model, 1, noise_mm=0.0, smooth_frames=1)
    result = calibrate(model, y, loss="linear")
    assert result.converged
    assert result.residual_rms_mm < 1e-3
    assert_allclose(result.params, params, atol=1e-3)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_default_noise_meets_the_accuracy_goal(model, seed: int) -> None:
    params, y = subject_markers(model, seed, noise_mm=0.5)
    result = calibrate(model, y)
    assert result.converged and len(result.frames) == 10
    assert np.all(np.abs(result.params[:2] - params[:2]) < 2.0)  # bone lengths
    assert np.linalg.norm(result.params[2:5] - params[2:5]) < 5.0  # shoulder offset
    assert result.residual_rms_mm < 1.5


def test_parameters_stay_inside_their_bounds(model) -> None:
    params, y = subject_markers(model, 5, noise_mm=0.5)
    tight = DEVIATION.copy()
    tight[0] = 1.0  # l_ua may move only 1 mm from the nominal 300 mm
    result = calibrate_subject(y, model, NOMINAL_PARAMS, tight, LIMITS[:, 0], LIMITS[:, 1], CalibrateConfig(), seed=0)
    assert abs(result.params[0] - NOMINAL_PARAMS[0]) <= 1.0 + 1e-9
    if abs(params[0] - NOMINAL_PARAMS[0]) > 2.0:
        assert "l_ua_mm" in result.at_bounds
    assert np.all(result.q_rad >= LIMITS[:, 0] - 1e-12) and np.all(result.q_rad <= LIMITS[:, 1] + 1e-12)


def test_a_ghost_marker_does_not_bias_the_robust_fit(model) -> None:
    params, y = subject_markers(model, 6, noise_mm=0.5)
    chain = MarkerChain.from_model(model, NOMINAL_PARAMS)
    frames = choose_frames(y, 10, chain)
    bad = y.copy()
    bad[frames[3], 8] += [40.0, -30.0, 25.0]
    robust = calibrate(model, bad)
    plain = calibrate(model, bad, loss="linear")
    err_robust = np.abs(robust.params[:2] - params[:2]).max()
    err_plain = np.abs(plain.params[:2] - params[:2]).max()
    assert err_robust < 2.0
    assert err_robust < err_plain


def test_occluded_markers_drop_out_and_unusable_frames_are_skipped(model) -> None:
    params, y = subject_markers(model, 8, noise_mm=0.5)
    hand = model.support_slices["hand"]
    y[: len(y) // 2, hand] = np.nan  # the first half never shows the hand
    chain = MarkerChain.from_model(model, NOMINAL_PARAMS)
    frames = choose_frames(y, 10, chain)
    assert np.all(frames >= len(y) // 2)
    result = calibrate(model, y)
    assert result.converged
    with pytest.raises(ValueError, match="every support"):
        calibrate(model, np.where(np.arange(16)[None, :, None] >= hand.start, np.nan, y))


# --- verdicts and diagnoses: each names its rule, the measured value and the key ---------------------------------


def test_a_residual_above_the_limit_says_so_with_its_number(model) -> None:
    _, y = subject_markers(model, 2, noise_mm=0.5)
    settings = CalibrateConfig(max_residual_mm=0.05, n_restarts=0)
    result = calibrate_subject(y, model, NOMINAL_PARAMS, DEVIATION, LIMITS[:, 0], LIMITS[:, 1], settings, seed=0)
    assert result.optimiser_converged and not result.converged
    [rule] = verdict(result, settings)
    assert rule == (f"residual RMS {result.residual_rms_mm:.2f} mm above the limit 0.05 mm "
                    "(calibrate.max_residual_mm)")
    assert "did not converge" not in rule


def test_an_optimiser_stopped_by_max_nfev_did_not_converge(model) -> None:
    _, y = subject_markers(model, 2, noise_mm=0.5)
    settings = CalibrateConfig(max_nfev=1, n_restarts=0)
    result = calibrate_subject(y, model, NOMINAL_PARAMS, DEVIATION, LIMITS[:, 0], LIMITS[:, 1], settings, seed=0)
    assert not result.optimiser_converged
    assert verdict(result, settings)[0].startswith("did not converge: the optimiser met no tolerance within "
                                                   "calibrate.max_nfev=1 evaluations")


def test_too_many_outliers_reject_a_fit_whose_residual_is_fine(model) -> None:
    """Ghosts that the robust loss sets aside keep the inlier RMS low; the outlier share is what fails."""
    _, y = subject_markers(model, 6, noise_mm=0.5)
    frames = choose_frames(y, 10, MarkerChain.from_model(model, NOMINAL_PARAMS))
    bad = y.copy()
    rng = np.random.default_rng(0)
    samples = rng.choice(len(frames) * model.n_markers, 24, replace=False)  # 24 of the 160 samples: ghosts
    ghost = rng.normal(0.0, 1.0, (24, 3))
    ghost *= 60.0 / np.linalg.norm(ghost, axis=1, keepdims=True)
    bad[frames[samples // model.n_markers], samples % model.n_markers] += ghost
    settings = CalibrateConfig(n_restarts=0)
    result = calibrate_subject(bad, model, NOMINAL_PARAMS, DEVIATION, LIMITS[:, 0], LIMITS[:, 1], settings, seed=0)
    assert result.residual_rms_mm < settings.max_residual_mm and result.n_outliers > 0.1 * result.n_residuals
    [rule] = verdict(result, settings)
    share = 100 * result.n_outliers / result.n_residuals
    assert rule.startswith(f"outliers {share:.1f} % > 10 % (calibrate.max_outlier_fraction): "
                           f"{result.n_outliers} of {result.n_residuals} marker samples further than "
                           "calibrate.outlier_mm=15 mm from the fit")
    relaxed = CalibrateConfig(n_restarts=0, max_outlier_fraction=0.2)
    assert verdict(result, relaxed) == []


def test_a_parameter_at_its_bound_names_the_key_to_widen(model) -> None:
    params, y = subject_markers(model, 5, noise_mm=0.5)
    tight = DEVIATION.copy()
    tight[0] = 1.0  # l_ua may move only 1 mm from the nominal 300 mm
    result = calibrate_subject(y, model, NOMINAL_PARAMS, tight, LIMITS[:, 0], LIMITS[:, 1], CalibrateConfig(), seed=0)
    assert abs(params[0] - NOMINAL_PARAMS[0]) > 2.0  # the true length lies outside the box
    side, bound = ("lower", 299.0) if params[0] < NOMINAL_PARAMS[0] else ("upper", 301.0)
    sentences = bound_sentences(result, model, LIMITS[:, 0], LIMITS[:, 1], from_config=False)
    assert (f"l_ua_mm = {bound:.4g} at its {side} bound {bound:.4g} (the marker model's first estimate 300 "
            f"{'-' if side == 'lower' else '+'} calibrate.deviation_length_mm=1): widen "
            "calibrate.deviation_length_mm") in sentences
    assert "l_ua_mm" in result.at_bounds


def test_joint_angles_pinned_at_a_limit_name_the_limit(model) -> None:
    """A joint range that excludes part of the motion (here q3 above its median) pins the calibration frames."""
    rng = np.random.default_rng(9)
    params = subject_params(rng)
    trials = [make_trial(rng, model, params, (1, t, 1), n_frames=200, noise_mm=0.5) for t in range(1, 13)]
    y = np.concatenate([t.arm_chest_mm for t in trials])
    q3 = np.concatenate([t.q_rad[:, 2] for t in trials])
    lower = LIMITS[:, 0].copy()
    lower[2] = float(np.quantile(q3, 0.5))
    result = calibrate_subject(y, model, NOMINAL_PARAMS, DEVIATION, lower, LIMITS[:, 1], CalibrateConfig(), seed=0)
    pinned = int(np.sum(np.abs(result.q_rad[:, 2] - lower[2]) <= 1e-3))
    assert pinned >= 2
    sentences = bound_sentences(result, model, lower, LIMITS[:, 1], from_config=False)
    assert (f"q3 at its lower limit {lower[2]:g} rad in {pinned} of 10 calibration frames: "
            "widen arm.joint_limits_rad[2][0]") in sentences
