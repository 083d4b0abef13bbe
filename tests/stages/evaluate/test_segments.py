"""Segment detection on synthetic reach-hold-return and blended movements."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.stages.evaluate.segments import find_segment, joint_speed_norm

FS = 100.0
DIR = np.array([0.8, -0.4, 0.3, 1.0, 0.2, -0.1, 0.05])  # rad per unit move


def _h(u):
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def reach_hold_return(t):
    """Rest 0-0.5 s, reach 0.5-1.5 s, hold 1.5-2.5 s, return 2.5-3.5 s, rest to 4 s."""
    return np.outer(_h(t - 0.5) - _h(t - 2.5), DIR)


def _onset_end_times(threshold=0.05):
    """Where the minimum-jerk speed 30 u^2 (1 - u)^2 crosses threshold * its peak 1.875 (1 s moves)."""
    u = np.linspace(0, 1, 100001)
    above = u[30 * u**2 * (1 - u) ** 2 > threshold * 1.875]
    return 0.5 + above[0], 0.5 + above[-1]


def test_reach_hold_return_gives_the_reach() -> None:
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    seg = find_segment(t, reach_hold_return(t))
    on, off = _onset_end_times()
    assert seg.end_rule == "hold"
    assert abs(seg.start_s - on) <= 1.5 / FS  # first frame above 5 %
    assert abs(seg.end_s - off) <= 1.5 / FS  # first frame back below 5 %
    assert seg.end_s < 1.5 and seg.frames == slice(seg.first, seg.last + 1)


def test_noise_does_not_cut_the_reach_short() -> None:
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    q = reach_hold_return(t) + np.random.default_rng(0).normal(0, 2e-4, (t.size, 7))
    seg = find_segment(t, q)
    on, off = _onset_end_times()
    assert seg.end_rule == "hold" and abs(seg.start_s - on) < 0.05 and abs(seg.end_s - off) < 0.05


def test_blended_moves_end_at_the_speed_dip() -> None:
    """Reach straight into a transport (no stop): the first valley of the speed ends the segment."""
    t = np.arange(0, 3.0 + 1e-9, 1 / FS)
    q = np.outer(_h(t - 0.2), DIR) + np.outer(_h((t - 1.0) / 1.2), -0.7 * DIR[::-1])
    seg = find_segment(t, q)
    v = joint_speed_norm(t, q)
    assert seg.end_rule == "dip"
    assert 1.0 < seg.end_s < 1.3
    window = v[seg.last - 5 : seg.last + 6]
    assert v[seg.last] == window.min()


def test_whole_trial_and_hold_longer_than_the_pause() -> None:
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    q = reach_hold_return(t)
    whole = find_segment(t, q, mode="whole")
    assert (whole.first, whole.last, whole.end_rule) == (0, t.size - 1, "whole")
    # A hold must last min_hold_s: asking for 2 s makes the 1 s hold a dip, ended at its first frame
    # (on the exact speed: a low-pass filter would round the flat valley off) ...
    dip = find_segment(t, q, min_hold_s=2.0, lowpass_hz=None)
    v = joint_speed_norm(t, q)
    assert dip.end_rule == "dip" and dip.last == np.flatnonzero((v == 0) & (t > 1.0))[0]  # first frame at rest
    # ... and without dips (a prominence no valley reaches) the final rest, cut by the recording's end, is the hold.
    long = find_segment(t, q, min_hold_s=2.0, dip_prominence=1.5)
    assert long.end_rule == "hold" and long.end_s > 3.4


def test_a_start_up_blip_is_not_the_movement() -> None:
    """A filter's start-up transient (a short burst at the first frames) does not become the segment."""
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    q = reach_hold_return(t)
    q[:4] += np.outer(np.array([0.03, -0.02, 0.01, 0.0]), DIR)  # 4 frames of a jumpy start
    seg = find_segment(t, q)
    on, off = _onset_end_times()
    assert seg.end_rule == "hold" and abs(seg.start_s - on) < 0.05 and abs(seg.end_s - off) < 0.05


def test_the_speed_noise_floor_does_not_stretch_the_segment() -> None:
    """White angle noise raising the raw speed above 5 % of its peak at rest.

    The low-passed speed still finds the stop.
    """
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    q = reach_hold_return(t) + np.random.default_rng(1).normal(0, 1.5e-3, (t.size, 7))
    v_raw = joint_speed_norm(t, q)
    assert np.median(v_raw[(t > 1.6) & (t < 2.4)]) > 0.05 * v_raw.max()  # the raw speed never "stops"
    seg = find_segment(t, q)
    on, off = _onset_end_times()
    assert seg.end_rule == "hold" and abs(seg.start_s - on) < 0.08 and abs(seg.end_s - off) < 0.08


def test_segment_errors() -> None:
    t = np.arange(0, 4.0 + 1e-9, 1 / FS)
    q = reach_hold_return(t)
    with pytest.raises(ValueError, match="segment too short"):
        find_segment(t, q, min_duration_s=1.5)
    with pytest.raises(ValueError, match="no motion"):
        find_segment(t, np.zeros((t.size, 7)))
    with pytest.raises(ValueError, match="no stop"):
        find_segment(t, np.outer(t, DIR) + np.outer(0.01 * np.sin(t), DIR), dip_prominence=0.5)
    with pytest.raises(ValueError, match="segment mode"):
        find_segment(t, q, mode="reach")
    with pytest.raises(ValueError, match="strictly increasing"):
        find_segment(t[::-1], q)
