"""Synthetic movements look like the tasks and like human movement (pipeline.stages.synth.motion)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.config import ArmConfig
from pipeline.config.synth import MotionConfig
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.stages.synth.motion import draw_style, evaluate_plan, minimum_jerk, plan_trial
from pipeline.stages.synth.scripts import load_task_library

REPO = Path(__file__).resolve().parents[3]
LIMITS = np.array(ArmConfig().joint_limits_rad)
LIBRARY = load_task_library(REPO / "conf/synth/tasks.yaml", REPO / "conf/synth/key_poses.yaml", LIMITS)
RATE = 100.0


def _trials(task: int, n_subjects: int = 5, reps: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    cfg = MotionConfig()
    out = []
    for s in range(n_subjects):
        style = draw_style(np.random.default_rng([7, s]), LIBRARY.key_poses, cfg)
        for r in range(reps):
            plan = plan_trial(LIBRARY.scripts[task], LIBRARY.key_poses, style, np.random.default_rng([7, s, r]),
                              cfg, LIMITS)
            t = np.arange(int(plan.duration_s * RATE) + 1) / RATE
            out.append((t, evaluate_plan(plan, t, LIMITS)))
    return out


def _hand(q: np.ndarray) -> np.ndarray:
    return forward_kinematics(q, ArmGeometry()).hand_mm


def test_minimum_jerk_profile_is_smooth_and_bell_shaped() -> None:
    tau = np.linspace(0, 1, 1001)
    s = minimum_jerk(tau)
    v = np.gradient(s, tau)
    assert s[0] == 0 and s[-1] == 1
    assert abs(v[0]) < 1e-5 and abs(v[-1]) < 1e-5
    assert np.argmax(v) == 500 and v.max() == pytest.approx(1.875, rel=1e-3)


@pytest.mark.parametrize("task", sorted(LIBRARY.scripts))
def test_trials_last_2_to_10_s_stay_in_range_and_start_and_end_still(task: int) -> None:
    for t, q in _trials(task, n_subjects=3, reps=2):
        assert 2.0 <= t[-1] <= 10.0 + 1e-9
        assert np.all(q >= LIMITS[:, 0]) and np.all(q <= LIMITS[:, 1])
        speed = np.abs(np.diff(q, axis=0)) * RATE
        assert speed[:10].max() < 1e-9 and speed[-10:].max() < 1e-9  # rests before and after
        assert np.all(np.abs(np.diff(speed, axis=0)) * RATE < 60.0)  # no jumps: bounded acceleration


def test_exultation_raises_the_hand_above_the_head() -> None:
    for _, q in _trials(3):
        assert _hand(q)[:, 2].max() > 450.0  # mm above the shoulder


def test_drinking_brings_the_hand_to_the_mouth_and_holds_it_there() -> None:
    mouth = np.array([-150.0, 200.0, 90.0])
    for _, q in _trials(12):
        near = np.linalg.norm(_hand(q) - mouth, axis=1) < 120.0
        assert near.sum() / RATE > 1.5  # seconds spent near the mouth (the paper: drink for 3 s)


def test_book_is_taken_from_an_overhead_shelf() -> None:
    for _, q in _trials(14):
        assert _hand(q)[:, 2].max() > 300.0


def test_suitcase_goes_down_to_the_floor() -> None:
    for _, q in _trials(11):
        assert _hand(q)[:, 2].min() < -520.0


def test_greeting_oscillates_the_wrist_three_times() -> None:
    for _, q in _trials(6):
        wrist = q[:, 5]
        # Count local maxima of the wrist flexion with a prominence of at least 0.15 rad.
        from scipy.signal import find_peaks

        peaks, _ = find_peaks(wrist, prominence=0.15)
        assert len(peaks) == 3


def test_hand_speed_is_bell_shaped_in_a_single_reach() -> None:
    for _, q in _trials(9):
        hand = _hand(q)
        speed = np.linalg.norm(np.gradient(hand, 1 / RATE, axis=0), axis=1)
        from scipy.signal import find_peaks

        start = int(np.argmax(speed > 0.02 * speed.max()))
        stop = start + int(np.argmax(speed[start:] < 0.02 * speed.max() * (np.arange(len(speed) - start) > 10)))
        reach = speed[start:stop]
        # One speed peak, roughly in the middle of the reach (minimum jerk: exactly in the middle).
        peaks, _ = find_peaks(reach, prominence=0.1 * reach.max())
        assert len(peaks) == 1
        assert 0.3 < peaks[0] / len(reach) < 0.7


def test_subjects_and_repetitions_vary() -> None:
    trials = _trials(12, n_subjects=4, reps=2)
    durations = np.array([t[-1] for t, _ in trials])
    assert durations.std() > 0.2
    peak_elbow = np.array([q[:, 3].max() for _, q in trials])
    assert peak_elbow.std() > 0.02
    # Same subject: repetitions closer to each other than to other subjects.
    within = np.mean([abs(peak_elbow[2 * s] - peak_elbow[2 * s + 1]) for s in range(4)])
    assert within < np.ptp(peak_elbow)


def test_plan_is_deterministic_for_its_seed() -> None:
    a = _trials(21, n_subjects=1, reps=1)[0][1]
    b = _trials(21, n_subjects=1, reps=1)[0][1]
    assert_allclose(a, b, rtol=0, atol=0)
