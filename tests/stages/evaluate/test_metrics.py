"""Each metric recomputed by hand on small examples."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.motion.humanlike import finite_difference_derivatives, human_likeness
from pipeline.stages.evaluate.metrics import (
    endpoint_errors_rad,
    hand_path,
    hand_rmse_mm,
    joint_rmse_deg,
    joint_rmse_per_joint_deg,
    score_motions,
    speed_correlation,
    trial_metrics,
)

T3 = np.array([0.0, 1.0, 2.0])


def test_joint_rmse_by_hand() -> None:
    qh = np.zeros((3, 7))
    q = qh.copy()
    q[:, 0] = [0.1, -0.1, 0.1]  # joint 1 off by 0.1 rad everywhere
    q[2, 1] = 0.3  # joint 2 off by 0.3 rad at one sample
    per = joint_rmse_per_joint_deg(q, qh)
    np.testing.assert_allclose(per, np.degrees([0.1, np.sqrt(0.09 / 3), 0, 0, 0, 0, 0]), rtol=1e-12)
    assert joint_rmse_deg(q, qh) == pytest.approx(np.degrees(np.sqrt((3 * 0.01 + 0.09) / 21)), rel=1e-12)


def test_speed_correlation_by_hand() -> None:
    qh, q = np.zeros((3, 7)), np.zeros((3, 7))
    qh[:, 0] = [0.0, 1.0, 3.0]  # np.gradient: speeds 1, 1.5, 2
    q[:, 0] = [0.0, 2.0, 2.0]  # speeds 2, 1, 0
    assert speed_correlation(T3, q, qh) == pytest.approx(-1.0, abs=1e-12)
    assert speed_correlation(T3, 2 * qh, qh) == pytest.approx(1.0, abs=1e-12)
    assert np.isnan(speed_correlation(T3, np.ones((3, 7)), qh))  # a motionless profile


def test_endpoint_errors_by_hand() -> None:
    qh = np.zeros((3, 7))
    q = qh.copy()
    q[0, 3], q[0, 5] = 0.02, -0.05
    q[-1, 6] = 1e-3
    assert endpoint_errors_rad(q, qh) == pytest.approx((0.05, 1e-3), abs=1e-15)


def test_hand_rmse_by_hand_and_with_the_arm() -> None:
    qh = np.zeros((3, 7))
    q = qh.copy()
    q[:, 0] = [1.0, 2.0, 3.0]

    def fake(qq):
        return np.column_stack([qq[:, 0] * 10.0, np.zeros(len(qq)), np.zeros(len(qq))])

    assert hand_rmse_mm(q, qh, fake) == pytest.approx(np.sqrt((100 + 400 + 900) / 3), rel=1e-12)
    geom = ArmGeometry(300.0, 260.0, 80.0, (180.0, -60.0, 110.0))
    rng = np.random.default_rng(0)
    qh = rng.uniform(-0.5, 0.5, (4, 7))
    q = qh + rng.normal(0, 0.05, (4, 7))
    d = forward_kinematics(q, geom).hand_mm - forward_kinematics(qh, geom).hand_mm
    expected = np.sqrt(np.mean(np.sum(d**2, axis=1)))
    assert hand_rmse_mm(q, qh, hand_path(geom)) == pytest.approx(expected, rel=1e-12)
    assert hand_rmse_mm(qh, qh, hand_path(geom)) == 0.0


def test_trial_metrics_gathers_everything() -> None:
    t = np.linspace(0.0, 1.0, 101)
    h = t**3 * (10 - 15 * t + 6 * t**2)
    qh = np.outer(h, np.linspace(0.1, 0.7, 7))
    q = np.outer(t, np.linspace(0.1, 0.7, 7))

    def smooth(tt, qq):
        v, j = finite_difference_derivatives(tt, qq)
        hl = human_likeness(tt, v, j)
        return {"jerk_norm_rad": hl.jerk_norm_rad, "sparc": hl.sparc, "speed_peaks": hl.speed_peaks}

    m = trial_metrics(t, q, qh, hand=hand_path(ArmGeometry()), smoothness=smooth)
    assert m.joint_rmse_deg == pytest.approx(joint_rmse_deg(q, qh))
    assert m.joint_rmse_per_joint_deg == pytest.approx(joint_rmse_per_joint_deg(q, qh).tolist())
    assert m.start_error_rad == pytest.approx(0.0, abs=1e-15) and m.goal_error_rad == pytest.approx(0.0, abs=1e-15)
    assert m.hand_rmse_mm > 0 and -1 <= m.speed_correlation < 0.5  # flat vs bell-shaped speed
    assert set(m.smoothness) == {"jerk_norm_rad", "sparc", "speed_peaks"}
    assert np.isnan(trial_metrics(t, q, qh).hand_rmse_mm) and trial_metrics(t, q, qh).smoothness == {}
    with pytest.raises(ValueError, match="shape"):
        trial_metrics(t, q[:, :6], qh[:, :6])


def test_scoring_motions_together_equals_each_figure_alone() -> None:
    """score_motions on k motions gives each figure of the single-motion functions, for every motion."""
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 1.5, 90)
    u = t / 1.5
    qh = np.outer(u**3 * (10 - 15 * u + 6 * u**2), rng.uniform(-0.6, 0.6, 7)) + rng.uniform(-0.3, 0.3, 7)
    motions = qh[None] + 0.03 * rng.normal(size=(4, 1, 7)) * np.sin(np.pi * u)[None, :, None]
    motions = np.concatenate([motions, np.zeros((1, 90, 7))])  # a motionless one: NaN correlation
    geom = ArmGeometry(300.0, 260.0, 80.0, (180.0, -60.0, 110.0))
    hand = hand_path(geom)

    def smooth(tt, qs):
        return [{"peak": float(np.abs(np.gradient(q, tt, axis=0)).max())} for q in qs]

    scored = score_motions(t, motions, qh, hand=hand, smoothness=smooth)
    assert len(scored) == motions.shape[0]
    for q, m in zip(motions, scored, strict=True):
        assert m.joint_rmse_deg == pytest.approx(joint_rmse_deg(q, qh), rel=1e-12)
        np.testing.assert_allclose(m.joint_rmse_per_joint_deg, joint_rmse_per_joint_deg(q, qh), rtol=1e-12)
        start, goal = endpoint_errors_rad(q, qh)
        assert (m.start_error_rad, m.goal_error_rad) == (start, goal)
        np.testing.assert_allclose(m.speed_correlation, speed_correlation(t, q, qh), rtol=1e-12, equal_nan=True)
        assert m.hand_rmse_mm == pytest.approx(hand_rmse_mm(q, qh, hand), rel=1e-12)
        assert m.smoothness == {"peak": float(np.abs(np.gradient(q, t, axis=0)).max())}
    assert np.isnan(scored[-1].speed_correlation)
    with pytest.raises(ValueError, match="shape"):
        score_motions(t, motions[:, :, :6], qh)
