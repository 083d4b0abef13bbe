"""Eq. 4 affine time warping and the DTW / elastic alternatives."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.config import NormalizeConfig, resolve_config
from pipeline.stages.normalize.joint_trials import JointTrial
from pipeline.stages.normalize.time_warping import (
    AffineWarps,
    FlatReferenceError,
    PaddedTrials,
    ReferenceMeans,
    _accepted_warps,
    _warp_rejections,
    align_trials,
    apply_affine_warps,
    choose_reference,
    choose_references,
    dtw_normalize,
    elastic_normalize,
    fit_affine_warps,
    movement_spans,
    normalize_trials,
)
from testkit.joint_curves import RATE_HZ, TaskProfile, compose_config, warped_trial

DT = 1.0 / RATE_HZ
DEFAULTS = NormalizeConfig()  # the normalize section's defaults


@pytest.fixture
def profile() -> TaskProfile:
    return TaskProfile(np.random.default_rng(7), duration_s=3.0, n_moves=3)


def _reference(profile: TaskProfile) -> np.ndarray:
    return profile(np.arange(0.0, profile.duration_s + 1e-9, DT))


def test_padded_trials_interpolate_and_hold_ends() -> None:
    q = np.linspace(0, 1, 11)[:, None] * np.arange(1, 8)[None, :]  # slope j+1 per 10 frames
    pt = PaddedTrials.from_list([q, q[:5]], np.array([0.1, 0.1]))
    s = np.array([[-1.0, 0.05, 0.95, 5.0], [-1.0, 0.05, 0.35, 5.0]])
    v, dv = pt.evaluate(s, with_derivative=True)
    assert_allclose(v[0, :, 0], [0.0, 0.05, 0.95, 1.0])
    assert_allclose(v[1, :, 0], [0.0, 0.05, 0.35, 0.4])  # held at its own last frame
    assert_allclose(dv[0, 1:3, 2], [3.0, 3.0])
    assert_allclose(dv[:, [0, 3]], 0.0)  # zero slope outside the trial


def test_known_stretch_and_shift_recovered_within_2_percent(profile: TaskProfile) -> None:
    rng = np.random.default_rng(3)
    stretch = rng.uniform(0.7, 1.5, 40)
    shift = rng.uniform(-0.6, -0.1, 40)  # T < 0: the trial starts with extra rest
    curves = [warped_trial(profile, s, t)[1] for s, t in zip(stretch, shift, strict=True)]
    warps = fit_affine_warps(_reference(profile), DT, PaddedTrials.from_list(curves, np.full(40, DT)), DEFAULTS)
    assert_allclose(warps.stretch, stretch, rtol=0.02)
    assert_allclose(warps.shift_s, shift, rtol=0.02)
    assert np.all(warps.stretch > 0)
    assert np.max(warps.rms_rad) < 1e-3


def test_positive_shift_and_noise(profile: TaskProfile) -> None:
    """A trial that starts late (T > 0: window begins before the recording) and noisy samples."""
    rng = np.random.default_rng(4)
    stretch, shift = np.array([0.9, 1.2, 1.05]), np.array([0.2, 0.3, -0.2])
    curves = [warped_trial(profile, s, t)[1] for s, t in zip(stretch, shift, strict=True)]
    curves = [c + rng.normal(0, 0.003, c.shape) for c in curves]
    warps = fit_affine_warps(_reference(profile), DT, PaddedTrials.from_list(curves, np.full(3, DT)), DEFAULTS)
    assert_allclose(warps.stretch, stretch, rtol=0.02)
    assert_allclose(warps.shift_s, shift, rtol=0.02)


def test_warped_curves_match_the_reference(profile: TaskProfile) -> None:
    ref = _reference(profile)
    curves = [warped_trial(profile, s, t)[1] for s, t in ((0.8, -0.2), (1.3, -0.4))]
    pt = PaddedTrials.from_list(curves, np.full(2, DT))
    w = fit_affine_warps(ref, DT, pt, DEFAULTS)
    t_norm = np.linspace(0, 1, 100)
    out = apply_affine_warps(pt, w.stretch, w.shift_s, profile.duration_s, t_norm)
    assert_allclose(out, np.broadcast_to(profile(t_norm * profile.duration_s), out.shape), atol=2e-3)


def test_flat_reference_is_refused(profile: TaskProfile) -> None:
    flat = np.zeros((300, 7)) + 0.2
    pt = PaddedTrials.from_list([_reference(profile)], np.array([DT]))
    with pytest.raises(FlatReferenceError, match="flat reference"):
        fit_affine_warps(flat, DT, pt, DEFAULTS)


def test_choose_reference_takes_the_median_duration() -> None:
    keys = [(1, 1, 1), (1, 1, 2), (2, 1, 1), (2, 1, 2)]
    d = np.array([3.0, 1.0, 2.0, 2.0])
    assert choose_reference(d, keys, np.ones(4, bool)) == 2  # lower median, tie -> lowest key
    assert choose_reference(d, keys, np.zeros(4, bool)) == -1


def test_group_normalisation_is_relative_to_the_median_trial(profile: TaskProfile) -> None:
    """With a data-chosen reference, S_i and T_i compose with the reference's own warp."""
    rng = np.random.default_rng(5)
    stretch = rng.uniform(0.75, 1.3, 9)
    shift = rng.uniform(-0.5, -0.1, 9)
    trials = [JointTrial((s + 1, 1, 1), warped_trial(profile, a, b)[1], DT)
              for s, (a, b) in enumerate(zip(stretch, shift, strict=True))]
    opts = resolve_config(compose_config(["normalize.reference_iterations=0"])).normalize
    res = normalize_trials(trials, opts)
    ref = [i for i, t in enumerate(trials) if t.key == res.references["task-01"]][0]
    s_rel = stretch / stretch[ref]
    t_rel = shift - s_rel * shift[ref]
    assert len(res.rejected) == 0 and len(res.keys) == 9
    assert_allclose(res.stretch, s_rel, rtol=0.02)
    assert_allclose(res.shift_s, t_rel, rtol=0.02, atol=0.02 * profile.duration_s)
    assert res.curves.shape == (9, 100, 7) and np.all(np.isfinite(res.curves))


@pytest.mark.parametrize("initial_warp, reason", [("movement", "shape_mismatch"), ("duration", "warp_out_of_range")])
def test_half_a_trial_is_rejected(profile: TaskProfile, initial_warp: str, reason: str) -> None:
    """A trial holding only half of the motion cannot be aligned: recorded, not kept, with its reason."""
    good = [JointTrial((s, 1, 1), warped_trial(profile, 1.0 + 0.05 * s, -0.2)[1], DT) for s in range(1, 6)]
    half = warped_trial(profile, 1.0, -0.2)[1][:120]
    opts = resolve_config(compose_config(["normalize.reference_iterations=0",
                                          f"normalize.initial_warp={initial_warp}"])).normalize
    res = normalize_trials(good + [JointTrial((9, 1, 1), half, DT)], opts)
    assert (9, 1, 1) not in res.keys and len(res.keys) == 5
    assert Counter(r.reason for r in res.rejected) == {reason: 1}
    assert ("outside the trial" if reason == "warp_out_of_range" else "does not match") in res.rejected[0].detail


def test_another_task_in_the_group_is_a_shape_mismatch(profile: TaskProfile) -> None:
    other = TaskProfile(np.random.default_rng(70), duration_s=3.0, n_moves=3)
    good = [JointTrial((s, 1, 1), warped_trial(profile, 1.0 + 0.05 * s, -0.2)[1], DT) for s in range(1, 6)]
    stray = JointTrial((9, 1, 1), warped_trial(other, 1.4, -0.2)[1], DT)  # the longest: not the reference
    res = normalize_trials(good + [stray], DEFAULTS)
    assert (9, 1, 1) not in res.keys and len(res.keys) == 5
    assert [r.reason for r in res.rejected] == ["shape_mismatch"]
    assert "normalize.max_shape_residual=1.0" in res.rejected[0].detail


def test_movement_spans_ignore_the_rest_around_the_movement(profile: TaskProfile) -> None:
    """The span of one movement is the same however long the recording rests before and after it (and with noise)."""
    rng = np.random.default_rng(8)
    _, q = warped_trial(profile, 1.0, 0.0, pad_end_s=0.0)

    def hold(row, n):
        return np.repeat(row[None], n, axis=0)

    padded = [q, np.concatenate([hold(q[0], 150), q, hold(q[-1], 40)]),
              np.concatenate([hold(q[0], 20), q, hold(q[-1], 300)])]
    padded = [c + rng.normal(0.0, 0.002, c.shape) for c in padded]
    start, end = movement_spans(PaddedTrials.from_list(padded, np.full(3, DT)), DEFAULTS.movement_quantile)
    lead = np.array([0.0, 1.5, 0.2])  # s of rest added before the movement
    assert_allclose(start - lead, start[0], atol=0.02)
    assert_allclose(end - lead, end[0], atol=0.02)
    assert 0.3 < start[0] < end[0] < profile.duration_s - 0.3  # inside the movement, not at the rest


def test_a_reach_twice_as_slow_with_less_rest_is_aligned(profile: TaskProfile) -> None:
    """Recorded reaches of one task differ in speed by 2x, the recordings resting as long as the operator let them.

    The movement span warp starts the fit where eq. 4's minimum is; the duration ratio (S = 0.88 here) is too far
    from it.
    """
    _, ref = warped_trial(profile, 1.0, -1.0, pad_end_s=1.0)  # 3 s of movement profile with 1 s more rest each side
    time_s, slow = warped_trial(profile, 2.0, 0.0, pad_end_s=0.0)  # twice as slow ...
    keep = (time_s >= 0.75) & (time_s <= time_s[-1] - 0.75)  # ... with 0.15 s of rest each side
    slow = slow[keep]
    trials = PaddedTrials.from_list([slow], np.array([DT]))
    warps = fit_affine_warps(ref, DT, trials, DEFAULTS)
    assert abs(warps.initial_stretch[0] - 2.0) < 0.1  # the spans already give it
    assert_allclose(warps.stretch, 2.0, rtol=0.02)
    assert not warps.at_bound[0] and warps.rms_rad[0] < 1e-2
    old = fit_affine_warps(ref, DT, trials, NormalizeConfig(initial_warp="duration"))
    assert old.initial_stretch[0] < 1.0 and old.rms_rad[0] > 5 * warps.rms_rad[0]


def _warps(**changes) -> AffineWarps:
    """One trial's eq. 4 result: a clean interior fit, with some fields changed."""

    def one(v):
        return np.array([v])

    fields = {"stretch": one(1.1), "shift_s": one(-0.1), "rms_rad": one(0.01), "extrapolated_fraction": one(0.0),
              "coverage": one(0.9), "at_bound": one(False), "initial_stretch": one(1.3), "initial_shift_s": one(0.2),
              "initial_rms_rad": one(0.05), "initial_extrapolated_fraction": one(0.4), "initial_coverage": one(1.0),
              "initial_from_movement": one(True), "reference_spread_rad": one(0.2)}
    return AffineWarps(**{k: one(v) if np.isscalar(v) else v for k, v in {**fields, **changes}.items()})


@pytest.mark.parametrize("changes, kept, stretch, reason", [
    ({}, True, 1.1, None),  # eq. 4's own minimum
    ({"at_bound": True}, True, 1.3, None),  # no interior minimum: the movement span warp, whatever its window
    ({"coverage": 0.3}, True, 1.3, None),  # a window covering too little of the trial: the same
    ({"at_bound": True, "initial_from_movement": False}, False, 1.1, "warp_out_of_range"),  # nothing to fall back on
    ({"rms_rad": 0.25}, False, 1.1, "shape_mismatch"),  # 1.25 x the reference's spread
    ({"at_bound": True, "initial_rms_rad": 0.3}, False, 1.3, "shape_mismatch"),
])
def test_which_warp_a_trial_keeps(changes, kept, stretch, reason) -> None:
    warps = _warps(**changes)
    s, _, _, keep, fallback = _accepted_warps(warps, DEFAULTS)
    assert keep[0] == kept and s[0] == stretch and fallback[0] == (stretch == 1.3)
    rejections = _warp_rejections(warps, DEFAULTS, keep, fallback, [(1, 2, 3)])
    assert [r.reason for r in rejections] == ([] if reason is None else [reason])
    duration = _accepted_warps(warps, NormalizeConfig(initial_warp="duration"))
    assert not duration[4].any()  # no fallback: the earlier method


def test_dtw_aligns_and_summarises_the_warp(profile: TaskProfile) -> None:
    ref = _reference(profile)
    stretch, shift = np.array([0.8, 1.25]), np.array([-0.3, -0.1])
    curves = [warped_trial(profile, s, t, pad_end_s=0.0)[1] for s, t in zip(stretch, shift, strict=True)]
    t_norm = np.linspace(0, 1, 100)
    res = dtw_normalize(ref, DT, curves, np.full(2, DT), t_norm, DEFAULTS)
    target = profile(t_norm * profile.duration_s)
    assert np.max(np.abs(res.curves - target[None])) < 0.05
    # The affine summary of a DTW path is close to, not exactly, eq. 4's.
    assert_allclose(res.stretch, stretch, rtol=0.1)


def test_elastic_registration_aligns(profile: TaskProfile) -> None:
    ref = _reference(profile)
    curves = [warped_trial(profile, s, t)[1] for s, t in ((0.85, -0.2), (1.2, -0.3), (1.0, -0.1))]
    t_norm = np.linspace(0, 1, 60)
    res = elastic_normalize(ref, DT, curves, np.full(3, DT), t_norm, DEFAULTS)
    target = profile(t_norm * profile.duration_s)
    lin = [np.abs(res.extra["gamma"][i] - t_norm).max() for i in range(3)]
    err = np.abs(res.curves - target[None]).max(axis=(1, 2))
    assert np.all(np.isfinite(res.curves))
    assert np.all(np.diff(res.extra["gamma"], axis=1) >= -1e-12)  # warps are monotone
    assert max(lin) > 0.01  # it did warp
    assert np.max(err) < 0.15


def _two_task_trials(n_subjects: int = 6) -> list[JointTrial]:
    """Trials of two tasks over several subjects, with a noisy warp each (and one too short to align)."""
    rng = np.random.default_rng(11)
    profiles = {1: TaskProfile(np.random.default_rng(1), duration_s=3.0, n_moves=3),
                2: TaskProfile(np.random.default_rng(2), duration_s=2.0, n_moves=2)}
    trials = []
    for s in range(1, n_subjects + 1):
        for task, profile in profiles.items():
            for rep in (1, 2):
                q = warped_trial(profile, rng.uniform(0.75, 1.3), rng.uniform(-0.5, -0.1))[1]
                trials.append(JointTrial((s, task, rep), q + rng.normal(0, 0.002, q.shape), DT))
    trials[5] = JointTrial(trials[5].key, trials[5].q_rad[:90], DT)  # half a motion: no usable eq. 4 fit
    return trials


@pytest.mark.parametrize("overrides", [
    [], ["normalize.reference_iterations=1"], ["normalize.reference=global"], ["normalize.method=dtw"],
    pytest.param(["normalize.method=elastic"], marks=pytest.mark.slow),
])
def test_aligning_subject_by_subject_gives_the_bits_of_aligning_all_at_once(overrides: list[str]) -> None:
    """What the normalize stage does (references from the durations, then batches of subjects) is normalize_trials."""
    opts = resolve_config(compose_config(overrides)).normalize
    trials = _two_task_trials()
    whole = normalize_trials(trials, opts)
    chosen = choose_references({tr.key: tr.duration_s for tr in trials}, opts)
    by_key = {tr.key: tr for tr in trials}
    references = {g: by_key[k] for g, k in chosen.items()}
    batches = [[tr for tr in trials if tr.key[0] in subjects] for subjects in ({1}, {2, 3}, {4}, {5, 6})]
    for _ in range(opts.reference_iterations):
        means = ReferenceMeans()
        for batch in batches:
            means.add(align_trials(batch, references, opts), opts)
        references = means.references(references, whole.t_norm)
    parts = [align_trials(batch, references, opts) for batch in batches]
    assert chosen == whole.references
    assert [k for p in parts for k in p.keys] == whole.keys
    for name in ("curves", "stretch", "shift_s", "rms_rad", "reference_duration_s"):
        assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))
    assert sorted(r for p in parts for r in p.rejected) == sorted(whole.rejected)
    assert sorted(k for p in parts for k in p.movement_warp_keys) == whole.movement_warp_keys
    if opts.method == "affine" and opts.reference == "per_task":
        # Half a motion: its eq. 4 fit is unusable, so it keeps the movement span warp (or is rejected by shape).
        assert trials[5].key in whole.movement_warp_keys or [r.reason for r in whole.rejected] == ["shape_mismatch"]


def test_a_refined_reference_is_the_mean_of_the_aligned_trials() -> None:
    opts = resolve_config(compose_config(["normalize.reference_iterations=0"])).normalize
    trials = _two_task_trials(3)
    result = normalize_trials(trials, opts)
    by_key = {tr.key: tr for tr in trials}
    references = {g: by_key[k] for g, k in result.references.items()}
    means = ReferenceMeans()
    means.add(result, opts)
    refined = means.references(references, result.t_norm)
    in_task_1 = np.array([k[1] == 1 for k in result.keys])
    expected = result.curves[in_task_1].mean(axis=0)
    n = references["task-01"].q_rad.shape[0]
    assert refined["task-01"].q_rad.shape == (n, 7) and refined["task-01"].dt_s == references["task-01"].dt_s
    assert_allclose(refined["task-01"].q_rad[[0, -1]], expected[[0, -1]])
