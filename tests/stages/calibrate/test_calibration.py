"""Eq. 1-2 calibration (pipeline.stages.calibrate.calibration) on synthetic subjects built from the core model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.markers.chain import MarkerChain
from pipeline.core.markers.models import NOMINAL_PARAMS, RigidSupportMarkerModel
from pipeline.stages.calibrate.calibration import calibrate_subject, choose_frames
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
