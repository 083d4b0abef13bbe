"""The human floors (human_repeat, human_others), their endpoint correction, and the DMP baseline."""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from pipeline.config import resolve_config
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.folds import Fold
from pipeline.stages.evaluate.methods import DMPMethod, MinimumJerk, endpoint_corrected, resample_at
from pipeline.stages.evaluate.protocol import HumanSegment, ModelSettings, evaluate_fold, segment_features
from pipeline.stages.evaluate.segments import Segment
from testkit.joint_curves import compose_config
from tests.stages.evaluate.conftest import Q0, Q1


@cache
def _default_settings() -> ModelSettings:
    cfg = resolve_config(compose_config(["+stage=evaluate"]))
    return ModelSettings.from_config(cfg.evaluate, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, 0)


def _settings(*methods: str) -> ModelSettings:
    return replace(_default_settings(), methods=methods)


def _seg(subject: int, task: int, rep: int, time_s: np.ndarray, q: np.ndarray) -> HumanSegment:
    n = time_s.size
    return HumanSegment(TrialKey(subject, task, rep), Segment(0, n - 1, 0.0, float(time_s[-1]), "hold"), 0, n - 1,
                        time_s, q)


def _move(rng: np.random.Generator, duration_s: float, bump: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    u = t / t[-1]
    h = u**3 * (10 - 15 * u + 6 * u**2)
    a, b = Q0 + rng.normal(0, 0.1, 7), Q1 + rng.normal(0, 0.1, 7)
    return t, a + np.outer(h, b - a) + np.outer(np.sin(np.pi * u), rng.normal(0, bump, 7))


def _run(segments, train, test, *methods):
    settings = _settings(*methods)
    fold = Fold(train=np.array(train), test=np.array(test),
                test_subjects=tuple(sorted({segments[i].key.subject for i in test})))
    return evaluate_fold(0, fold, segments, segment_features(segments, settings), {}, ("per_task",), settings, 2)


def _rows(outcome, method):
    return {(r["subject"], r["task"], r["rep"]): r for r in outcome.rows if r["method"] == method}


def test_endpoint_correction_meets_both_ends_and_keeps_the_shape() -> None:
    rng = np.random.default_rng(0)
    u = np.linspace(0.0, 1.0, 57)
    r = rng.normal(size=(57, 7)).cumsum(axis=0) * 0.01
    q = endpoint_corrected(u, r, r[0], r[-1], Q0, Q1)
    np.testing.assert_allclose(q[0], Q0, atol=1e-12)
    np.testing.assert_allclose(q[-1], Q1, atol=1e-12)
    # The correction is the straight line between the two end offsets.
    np.testing.assert_allclose(q - r, np.outer(1 - u, Q0 - r[0]) + np.outer(u, Q1 - r[-1]), atol=1e-14)
    # A template already at the ends is left alone.
    np.testing.assert_array_equal(endpoint_corrected(u, r, r[0], r[-1], r[0], r[-1]), r)


def test_identical_repetitions_give_human_repeat_zero() -> None:
    rng = np.random.default_rng(1)
    train = [_seg(1, 1, k, *_move(rng, 0.8 + 0.1 * k)) for k in range(1, 4)]
    t, q = _move(rng, 1.0)
    same = [_seg(2, 1, k, t, q) for k in range(1, 4)]
    out = _run(train + same, [0, 1, 2], [3, 4, 5], "min_jerk", "human_repeat")
    rows = _rows(out, "human_repeat")
    assert len(rows) == 3 and not out.skipped
    for r in rows.values():
        assert r["status"] == "ok" and r["reference"] and not r["closest"] and r["n_training"] == 2
        assert r["joint_rmse_deg"] == pytest.approx(0.0, abs=1e-12)
        assert max(r["start_error_rad"], r["goal_error_rad"]) < 1e-12


def test_human_repeat_is_the_median_over_the_other_repetitions_recomputed() -> None:
    rng = np.random.default_rng(2)
    train = [_seg(1, 1, k, *_move(rng, 1.0)) for k in range(1, 4)]
    held = [_seg(2, 1, k, *_move(rng, 0.7 + 0.2 * k, bump=0.1)) for k in range(1, 5)]
    out = _run(train + held, [0, 1, 2], [3, 4, 5, 6], "human_repeat")
    rows = _rows(out, "human_repeat")
    for seg in held:
        u = seg.time_s / seg.duration_s
        errs = []
        for other in held:
            if other.key == seg.key:
                continue  # the scored trial never serves as its own floor
            r = resample_at(other.time_s, other.q_rad, u)
            q = endpoint_corrected(u, r, other.q_rad[0], other.q_rad[-1], seg.q_rad[0], seg.q_rad[-1])
            errs.append(np.degrees(np.sqrt(np.mean((q - seg.q_rad) ** 2))))
        row = rows[tuple(seg.key)]
        assert len(errs) == 3 and row["n_training"] == 3
        assert row["joint_rmse_deg"] == pytest.approx(float(np.median(errs)), rel=1e-12)


def test_a_person_without_another_repetition_gets_no_human_repeat_row_but_a_reason() -> None:
    rng = np.random.default_rng(3)
    segs = [_seg(1, 1, k, *_move(rng, 1.0)) for k in range(1, 4)] + [_seg(2, 1, 1, *_move(rng, 1.0))]
    out = _run(segs, [0, 1, 2], [3], "min_jerk", "human_repeat", "human_others")
    assert not _rows(out, "human_repeat")
    assert out.skipped == [(TrialKey(2, 1, 1), "human_repeat", "subject 2 has no other repetition of task 1")]
    assert _rows(out, "human_others")[(2, 1, 1)]["status"] == "ok"


def test_human_others_is_the_blended_mean_of_the_training_people_recomputed() -> None:
    rng = np.random.default_rng(4)
    segs = [_seg(s, 1, k, *_move(rng, 0.8 + 0.1 * k)) for s in (1, 3) for k in range(1, 4)]
    segs.append(_seg(2, 1, 1, *_move(rng, 1.1)))
    settings = _settings("human_others")
    out = _run(segs, list(range(6)), [6], "human_others")
    row = _rows(out, "human_others")[(2, 1, 1)]
    grid = np.linspace(0.0, 1.0, settings.n_samples)
    mean = np.mean([resample_at(s.time_s, s.q_rad, grid) for s in segs[:6]], axis=0)
    seg = segs[6]
    u = seg.time_s / seg.duration_s
    q = endpoint_corrected(u, resample_at(grid, mean, u), mean[0], mean[-1], seg.q_rad[0], seg.q_rad[-1])
    assert row["n_training"] == 6 and row["training_group"] == "task 1" and row["reference"]
    assert row["joint_rmse_deg"] == pytest.approx(np.degrees(np.sqrt(np.mean((q - seg.q_rad) ** 2))), rel=1e-12)


def test_dmp_starts_at_the_start_and_reaches_the_goal() -> None:
    rng = np.random.default_rng(5)
    grid = np.linspace(0.0, 1.0, 100)
    curves = np.stack([resample_at(*_move(rng, 1.0), grid) for _ in range(8)])
    dmp = DMPMethod.from_curves(curves)
    for duration in (0.6, 1.4):
        t = np.arange(0.0, duration + 1e-9, 0.01)
        q0, q1 = Q0 + rng.normal(0, 0.2, 7), Q1 + rng.normal(0, 0.2, 7)
        q = dmp.generate(q0, q1, duration, t)
        assert q.shape == (t.size, 7)
        np.testing.assert_allclose(q[0], q0, atol=1e-12)
        assert np.abs(q[-1] - q1).max() < 5e-3  # the spring-damper's residual at t = T
        assert np.abs(q - q1).max() > 0.1  # it moves: not a constant at the goal


def test_dmp_of_one_demonstration_reproduces_it_between_its_own_ends() -> None:
    t = np.linspace(0.0, 1.0, 100)
    demo = MinimumJerk().generate(Q0, Q1, 1.0, t)
    q = DMPMethod(demo, n_weights_per_dim=30).generate(Q0, Q1, 2.0, 2.0 * t)  # its duration rescales time only
    assert np.degrees(np.abs(q - demo).max()) < 1.5  # of a 50 deg move


@pytest.mark.parametrize("smooth_scaling", [False, True])
def test_dmp_roll_outs_equal_the_library_run_at_the_segment_duration(smooth_scaling: bool) -> None:
    """F + a q0 + b q1 from three roll-outs on normalised time is the library's own run at duration T."""
    from movement_primitives.dmp import DMP

    rng = np.random.default_rng(11)
    grid = np.linspace(0.0, 1.0, 101)
    demo = np.stack([np.sin(3.0 * grid + j) * (1.0 - grid) + 0.2 * j for j in range(7)], axis=1)
    method = DMPMethod(demo, n_weights_per_dim=20, alpha_y=15.0, smooth_scaling=smooth_scaling)
    for duration in (0.37, 1.0, 1.73, 2.9):  # 1.73 s: np.arange gives the library one step past T
        q0, q1 = rng.normal(size=7), rng.normal(size=7)
        lib = DMP(n_dims=7, execution_time=1.0, dt=0.01, n_weights_per_dim=20, smooth_scaling=smooth_scaling,
                  alpha_y=15.0, beta_y=15.0 / 4.0)
        lib.imitate(grid, demo)
        lib.execution_time_, lib.dt_ = duration, duration / 100
        lib.configure(start_y=q0, goal_y=q1)
        t_lib, y_lib = lib.open_loop()
        inside = t_lib <= duration * (1 + 1e-9)
        t = np.linspace(0.0, duration, 57)
        expected = np.stack([np.interp(t, t_lib[inside], y_lib[inside, j]) for j in range(7)], axis=1)
        np.testing.assert_allclose(method.generate(q0, q1, duration, t), expected, rtol=0, atol=1e-12)
