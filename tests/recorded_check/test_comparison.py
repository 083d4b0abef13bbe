"""The recorded check's method on signals of known lag, offset, sign and scale (pipeline.recorded_check.comparison)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from pipeline.recorded_check.comparison import (
    best_lag_fit,
    fill_gaps,
    girdle_rotations,
    humerus_elevation_rad,
    lag_window,
    lagged_correlation,
    lowpass,
    markdown_table,
    point_speed,
    resample,
    speed_alignment,
    summarise,
)

RATE = 100.0


def _movement(n: int = 600, seed: int = 0) -> np.ndarray:
    """A smooth movement of about 60 deg range (deg), rest at both ends."""
    t = np.arange(n) / RATE
    rng = np.random.default_rng(seed)
    bumps = sum(a * np.exp(-0.5 * ((t - c) / w) ** 2)
                for a, c, w in zip(rng.uniform(20, 40, 3), rng.uniform(1.5, 4.5, 3), rng.uniform(0.3, 0.6, 3),
                                   strict=True))
    return 30.0 + bumps


def test_humerus_elevation_of_known_poses() -> None:
    q = np.zeros((4, 7))
    q[1, 2] = -np.pi / 2  # elevation joint down: arm hanging
    q[2, 2] = np.pi / 2  # arm pointing up
    q[3, 1] = 1.0  # a horizontal swing keeps the arm horizontal
    np.testing.assert_allclose(np.rad2deg(humerus_elevation_rad(q)), [90.0, 0.0, 180.0, 90.0], atol=1e-9)


def test_humerus_elevation_matches_the_closed_form(rng: np.random.Generator) -> None:
    q = rng.uniform(-1.5, 1.5, size=(200, 7))
    # R_ua e_y = Ry(q1) Rz(q2) Rx(q3) e_y has z = s1 s2 c3 + c1 s3 (ARM_MODEL.md).
    u_z = np.sin(q[:, 0]) * np.sin(q[:, 1]) * np.cos(q[:, 2]) + np.cos(q[:, 0]) * np.sin(q[:, 2])
    np.testing.assert_allclose(humerus_elevation_rad(q), np.arccos(-u_z), atol=1e-12)
    # q4..q7 do not move the humerus.
    q2 = q.copy()
    q2[:, 3:] = 0.0
    np.testing.assert_allclose(humerus_elevation_rad(q2), humerus_elevation_rad(q), atol=1e-15)


def test_humerus_elevation_in_the_girdle_frame(rng: np.random.Generator) -> None:
    """A girdle turned up by a about the lateral axis lowers the arm's elevation in its frame by a (forward arm)."""
    layout = rng.uniform(-40.0, 40.0, (4, 3)) + [150.0, -50.0, 30.0]
    angles = np.deg2rad([0.0, 20.0, 35.0])
    turned = Rotation.from_euler("x", angles[:, None]).as_matrix()  # (3, 3, 3)
    cluster = np.einsum("nij,mj->nmi", turned, layout) + rng.normal(0.0, 5.0, (3, 1, 3))  # and moved
    cluster[1, 0] = np.nan  # three markers still fix it
    frame = girdle_rotations(cluster, layout)
    np.testing.assert_allclose(frame, turned, atol=1e-9)
    q = np.zeros((3, 7))  # the arm forward, horizontal in the trunk frame
    np.testing.assert_allclose(np.rad2deg(humerus_elevation_rad(q, frame)), [90.0, 70.0, 55.0], atol=1e-9)
    frame[1] = np.nan  # an unknown girdle pose is bridged from its neighbours
    assert np.all(np.isfinite(humerus_elevation_rad(q, frame)))
    np.testing.assert_allclose(humerus_elevation_rad(q, np.broadcast_to(np.eye(3), (3, 3, 3))),
                               humerus_elevation_rad(q))


@pytest.mark.parametrize("lag", [0, 37, 120])
def test_a_known_lag_and_offset_are_recovered(lag: int, rng: np.random.Generator) -> None:
    ours = _movement()
    n = 400
    reference = ours[lag: lag + n] - 12.5 + rng.normal(0, 0.2, n)  # another zero, some noise
    fit = best_lag_fit(ours, reference, lag_window(len(ours), n, None, 0))
    assert fit.lag == lag
    assert fit.r > 0.999
    assert fit.rmse_deg == pytest.approx(0.2, rel=0.15)  # the noise, the offset removed
    assert fit.range_ratio == pytest.approx(1.0, abs=0.03)


def test_a_flipped_convention_and_a_smaller_range() -> None:
    ours = _movement()
    n, lag = 400, 50
    window = ours[lag: lag + n]
    reference = -(window - window.mean()) / 0.8 + 5.0  # opposite sign, 25 % more range
    fit = best_lag_fit(ours, reference, np.arange(0, 101))
    assert fit.lag == lag and fit.r == pytest.approx(-1.0, abs=1e-12)
    assert fit.range_ratio == pytest.approx(0.8)
    centred = window - window.mean()
    assert fit.rmse_deg == pytest.approx(np.sqrt(np.mean((centred - centred / 0.8) ** 2)))


def test_lagged_correlation_matches_numpy() -> None:
    ours, n = _movement(300), 120
    reference = _movement(120, seed=3)
    lags = np.array([0, 5, 90, 180])
    expected = [np.corrcoef(ours[k: k + n], reference)[0, 1] for k in lags]
    np.testing.assert_allclose(lagged_correlation(ours, reference, lags), expected, atol=1e-12)
    with pytest.raises(ValueError, match="do not fit"):
        lagged_correlation(ours, reference, np.array([181]))


def test_the_lag_window_is_clipped_to_full_overlap() -> None:
    np.testing.assert_array_equal(lag_window(100, 60, 5, 10), np.arange(0, 16))
    np.testing.assert_array_equal(lag_window(100, 60, 38, 10), np.arange(28, 41))
    np.testing.assert_array_equal(lag_window(100, 60, None, 10), np.arange(41))
    assert lag_window(50, 60, 0, 10).size == 0


def test_speed_alignment_finds_the_trimmed_start() -> None:
    """The database trims at the movement onset and gives the finger speed in its own unit."""
    t = np.arange(500) / RATE
    path = np.stack([300 * (1 - np.cos(np.pi * np.clip((t - 1.3) / 1.5, 0, 1))), 0 * t, 0 * t], axis=1)
    path[200:210] = np.nan  # an occluded fingertip is bridged
    speed = point_speed(path, RATE)
    start, n = 125, 160
    theirs = point_speed(path, RATE)[start: start + n] / 52.0
    theirs[np.isnan(theirs)] = 0.0
    found = speed_alignment(speed, resample(theirs, RATE, RATE))
    assert found is not None and abs(found - start) <= 1
    assert speed_alignment(speed[:100], theirs) is None  # the reference is longer than the trial


def test_resample_and_lowpass() -> None:
    x = np.linspace(0.0, 10.0, 51)  # 50 Hz, 1 s
    y = resample(x, 50.0, 100.0)
    assert len(y) == 101 and np.allclose(y, np.linspace(0.0, 10.0, 101))
    assert resample(x, 50.0, 50.0) is not None and len(resample(x, 50.0, 50.0)) == 51
    np.testing.assert_allclose(lowpass(np.full(200, 3.0), RATE, 10.0), 3.0)
    noisy = np.sin(2 * np.pi * 0.5 * np.arange(400) / RATE) + 0.3 * np.sin(2 * np.pi * 40 * np.arange(400) / RATE)
    smooth = np.sin(2 * np.pi * 0.5 * np.arange(400) / RATE)
    assert np.abs(lowpass(noisy, RATE, 10.0) - smooth)[30:-30].max() < 0.01  # away from the edges' transients
    np.testing.assert_array_equal(lowpass(noisy, RATE, 0.0), noisy)
    with pytest.raises(ValueError, match="Nyquist"):
        lowpass(noisy, RATE, 60.0)
    filled = fill_gaps(np.array([np.nan, 1.0, np.nan, 3.0, np.nan]))
    np.testing.assert_array_equal(filled, [1.0, 1.0, 2.0, 3.0, 3.0])


def test_summary_per_task_and_over_all() -> None:
    trials = pd.DataFrame({
        "angle": ["elbow_flexion"] * 4 + ["humerus_elevation"],
        "task": [9, 9, 12, 12, 9],
        "abs_r": [0.99, 0.97, 0.90, np.nan, 0.95],
        "rmse_deg": [1.0, 3.0, 5.0, np.nan, 2.0],
        "range_ratio": [1.0, 0.8, 1.2, np.nan, 1.1],
        "lag_s": [0.0, 0.02, -0.01, np.nan, 0.0],
    })
    s = summarise(trials).set_index(["angle", "task"])
    assert s.loc[("elbow_flexion", "9"), "abs_r_median"] == pytest.approx(0.98)
    assert s.loc[("elbow_flexion", "9"), "abs_r_min"] == pytest.approx(0.97)
    assert s.loc[("elbow_flexion", "12"), "n"] == 1  # the NaN row is not a compared trial
    assert s.loc[("elbow_flexion", "all"), "rmse_deg_median"] == pytest.approx(3.0)
    assert s.loc[("elbow_flexion", "all"), "range_ratio_max"] == pytest.approx(1.2)
    assert s.loc[("humerus_elevation", "all"), "n"] == 1
    table = markdown_table(summarise(trials), {"9": "forward reaching"})
    assert "| elbow_flexion | 9 forward reaching | 2 | 0.9800 | 0.9700 | 2.00 | 3.00 |" in table
