"""The compiled EKF / RTS kernel of pipeline.stages.identify.ekf against references and synthetic truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.config.identify import IdentifyConfig
from pipeline.core.markers.chain import MarkerChain, pose_from_supports
from pipeline.core.markers.models import RigidSupportMarkerModel
from pipeline.core.vocabulary.columns import FLAG_CLAMPED, FLAG_NO_MARKER, FLAG_SUPPORT_MISSING, FLAG_UNCERTAIN
from pipeline.stages.identify.ekf import initial_states, run_ekf
from testkit.arm_synthetic import LIMITS, make_trial, subject_params


@pytest.fixture(scope="module")
def model() -> RigidSupportMarkerModel:
    return RigidSupportMarkerModel()


@pytest.fixture(scope="module")
def subject(model: RigidSupportMarkerModel):
    rng = np.random.default_rng(7)
    params = subject_params(rng)
    trials = [make_trial(rng, model, params, (1, t, 1), n_frames=300) for t in range(1, 7)]
    return params, MarkerChain.from_model(model, params), trials


@dataclasses.dataclass(frozen=True)
class FilterSettings:
    """What the filter takes: the identify options and the joint limits D_q."""

    options: IdentifyConfig
    limits: tuple[np.ndarray, np.ndarray]


def settings(lower_rad=None, upper_rad=None, **kw) -> FilterSettings:
    base = {"process_std_rad": [0.003] * 7, "measurement_std_mm": 0.5, "initial_std_rad": 0.05, "gate_mm": 15.0,
            "max_iterations": 3, "relin_tol_rad": 0.02, "smoother": True}
    limits = (LIMITS[:, 0].copy() if lower_rad is None else lower_rad,
              LIMITS[:, 1].copy() if upper_rad is None else upper_rad)
    return FilterSettings(IdentifyConfig(**{**base, **kw}), limits)


def stacked(trials) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    y = np.concatenate([t.arm_chest_mm for t in trials])
    q = np.concatenate([t.q_rad for t in trials])
    offsets = np.concatenate([[0], np.cumsum([len(t.q_rad) for t in trials])])
    return y, q, offsets


def identify(chain: MarkerChain, y, offsets, s: FilterSettings):
    x0, _ = initial_states(y, offsets, chain, s.limits, 5)
    return run_ekf(y, offsets, chain, s.options, s.limits, x0)


def rmse_deg(a, b) -> np.ndarray:
    return np.degrees(np.sqrt(np.mean((a - b) ** 2, axis=0)))


def test_one_update_equals_the_covariance_form_ekf(subject) -> None:
    """Information-form update == K = P H^T (H P H^T + R)^-1 (plain EKF, one linearisation)."""
    _, chain, trials = subject
    y = trials[0].arm_chest_mm[:2].copy()
    y[1, 3] = np.nan  # a missing marker drops out of the update
    s = settings(max_iterations=1, gate_mm=np.inf, smoother=False, initial_std_rad=0.1)
    x0 = trials[0].q_rad[:1] + 0.01
    res = run_ekf(y, np.array([0, 2]), chain, s.options, s.limits, x0)
    # numpy reference
    q, P = x0[0].copy(), np.eye(7) * 0.1**2
    Q, sigma2 = np.diag(np.asarray(s.options.process_std_rad) ** 2), s.options.measurement_std_mm**2
    for k in range(2):
        if k:
            P = P + Q
        f, J = chain.predict(q)
        vis = np.all(np.isfinite(y[k]), axis=-1)
        H = J[0][vis].reshape(-1, 7)
        r = (y[k][vis] - f[0][vis]).reshape(-1)
        S = H @ P @ H.T + sigma2 * np.eye(len(r))
        K = P @ H.T @ np.linalg.inv(S)
        q = q + K @ r
        P = (np.eye(7) - K @ H) @ P
        assert_allclose(res.q_rad[k], q, atol=1e-10)
    assert_array_equal(res.n_used, [16, 15])


def test_rts_smoother_matches_a_reference_pass(subject) -> None:
    _, chain, trials = subject
    y, offsets = trials[1].arm_chest_mm[:60], np.array([0, 60])
    s = settings(max_iterations=1, gate_mm=np.inf)
    x0 = trials[1].q_rad[:1]
    smooth = run_ekf(y, offsets, chain, s.options, s.limits, x0).q_rad
    # Reference: forward EKF keeping P_{k|k}, then the textbook RTS recursion.
    q, P = x0[0].copy(), np.eye(7) * s.options.initial_std_rad**2
    Q, sigma2 = np.diag(np.asarray(s.options.process_std_rad) ** 2), s.options.measurement_std_mm**2
    xf, Pf = [], []
    for k in range(60):
        if k:
            P = P + Q
        f, J = chain.predict(q)
        vis = np.all(np.isfinite(y[k]), axis=-1)
        H = J[0][vis].reshape(-1, 7)
        r = (y[k][vis] - f[0][vis]).reshape(-1)
        P = np.linalg.inv(np.linalg.inv(P) + H.T @ H / sigma2)
        q = q + P @ H.T @ r / sigma2
        xf.append(q.copy())
        Pf.append(P.copy())
    xs = [xf[-1]]
    for k in range(58, -1, -1):
        C = Pf[k] @ np.linalg.inv(Pf[k] + Q)
        xs.insert(0, xf[k] + C @ (xs[0] - xf[k]))
    assert_allclose(smooth, np.array(xs), atol=1e-8)


def test_accuracy_on_noisy_occluded_trials(subject) -> None:
    _, chain, trials = subject
    y, q, offsets = stacked(trials)
    res = identify(chain, y, offsets, settings())
    assert np.all(np.isfinite(res.q_rad))
    assert np.all(rmse_deg(res.q_rad, q) < 1.0)
    filtered = identify(chain, y, offsets, settings(smoother=False)).q_rad
    # Offline smoothing gains over the paper's forward filter on every joint.
    assert np.all(rmse_deg(res.q_rad, q) < rmse_deg(filtered, q))
    assert np.all(rmse_deg(filtered, q) < 1.5)


def test_deterministic(subject) -> None:
    _, chain, trials = subject
    y, _, offsets = stacked(trials[:2])
    a = identify(chain, y, offsets, settings())
    b = identify(chain, y, offsets, settings())
    assert_array_equal(a.q_rad, b.q_rad)


def test_frames_without_markers_only_predict_and_are_flagged(subject) -> None:
    _, chain, trials = subject
    y, q, offsets = stacked(trials[:1])
    y[100:120] = np.nan
    res = identify(chain, y, offsets, settings())
    assert np.all(res.flags[100:120] & FLAG_NO_MARKER)
    assert not np.any(res.flags[:100] & FLAG_NO_MARKER)
    assert np.all(res.n_used[100:120] == 0)
    assert np.all(np.isfinite(res.q_rad))
    # forward filter holds the last estimate through the gap (random walk prediction)
    assert_array_equal(res.q_filtered_rad[100:120], np.repeat(res.q_filtered_rad[99:100], 20, axis=0))


def test_a_support_missing_for_a_stretch(subject, model) -> None:
    _, chain, trials = subject
    y, q, offsets = stacked(trials[:1])
    y[50:110, model.support_slices["hand"]] = np.nan
    res = identify(chain, y, offsets, settings())
    assert np.all(res.flags[50:110] & FLAG_SUPPORT_MISSING)
    assert np.all(res.flags[70:110] & FLAG_UNCERTAIN)  # the wrist's std grows while the hand is away
    assert np.mean(res.flags[160:] & FLAG_UNCERTAIN > 0) < 0.05
    assert np.all(res.std_rad[100, 5:] > 3 * res.std_rad[200, 5:])
    assert np.all(np.isfinite(res.q_rad))
    # the other supports still fix the shoulder and elbow
    assert np.all(rmse_deg(res.q_rad[50:110, :5], q[50:110, :5]) < 1.5)
    # and the hand is back on track once it reappears
    assert np.all(rmse_deg(res.q_rad[150:], q[150:]) < 1.0)


def test_innovation_gate_rejects_jumps(subject) -> None:
    _, chain, trials = subject
    y, q, offsets = stacked(trials[:2])
    clean = identify(chain, y, offsets, settings()).q_rad
    bad = y.copy()
    bad[80:100, 2] += [60.0, -40.0, 30.0]  # a ghost on an upper-arm marker
    bad[200:230, 14] = bad[200:230, 15]  # two hand markers swapped onto each other
    gated = identify(chain, bad, offsets, settings())
    ungated = identify(chain, bad, offsets, settings(gate_mm=np.inf))
    assert gated.n_gated[80:100].sum() >= 20
    assert gated.n_gated[200:230].sum() >= 30
    assert not gated.used[80:100, 2].any()
    assert np.max(np.abs(np.degrees(gated.q_rad - clean))) < 0.5
    assert np.max(np.abs(np.degrees(ungated.q_rad - clean))) > 2.0


def test_estimates_stay_inside_the_joint_limits(subject) -> None:
    _, chain, trials = subject
    y, q, offsets = stacked(trials[:2])
    lo, hi = LIMITS[:, 0].copy(), LIMITS[:, 1].copy()
    mid = np.median(q, axis=0)
    lo[3], hi[3] = mid[3] - 0.1, mid[3] + 0.1  # a tight elbow range the motion leaves
    res = identify(chain, y, offsets, settings(lower_rad=lo, upper_rad=hi))
    assert np.all(res.q_rad >= lo - 1e-12) and np.all(res.q_rad <= hi + 1e-12)
    assert np.any(res.flags & FLAG_CLAMPED)


def test_initial_state_and_closed_form_pose(subject) -> None:
    _, chain, trials = subject
    trial = trials[3]
    guess = pose_from_supports(trial.arm_chest_mm[:5], chain, LIMITS[:, 0], LIMITS[:, 1])
    assert np.all(rmse_deg(guess, trial.q_rad[:5]) < 3.0)
    x0, rms = initial_states(trial.arm_chest_mm, np.array([0, len(trial.q_rad)]), chain, settings().limits, 5)
    assert np.all(np.abs(np.degrees(x0[0] - trial.q_rad[2])) < 1.0)
    # a least-squares optimum fits the static start at least as well as the true pose does
    f = chain.predict(np.repeat(trial.q_rad[2:3], 5, axis=0))[0]
    rms_truth = np.sqrt(np.nanmean(np.sum((trial.arm_chest_mm[:5] - f) ** 2, axis=-1)))
    assert rms[0] <= rms_truth + 1e-9


def test_the_hand_is_found_again_when_the_state_is_far_off(model) -> None:
    """A support that reappears far from the prediction pulls the state back (it is not gated away)."""
    rng = np.random.default_rng(11)
    params = subject_params(rng)
    chain = MarkerChain.from_model(model, params)
    trial = make_trial(rng, model, params, (1, 1, 1), n_frames=300, occlusion=0.0)
    y = trial.arm_chest_mm.copy()
    hand = model.support_slices["hand"]
    y[:100, hand] = np.nan  # the hand is hidden at the start ...
    x0 = trial.q_rad[:1].copy()
    x0[0, 5:] += [0.5, -0.4]  # ... so a wrong initial wrist pose goes unnoticed (~40 mm off at the hand)
    res = run_ekf(y, np.array([0, 300]), chain, settings(smoother=False).options, settings().limits, x0)
    assert not res.n_gated[100:].any()
    assert np.all(res.used[100:, hand])
    assert np.all(rmse_deg(res.q_rad[110:], trial.q_rad[110:]) < 1.5)  # forward filter, unsmoothed chest frame


def test_the_chi3_median_is_scipys() -> None:
    from scipy.stats import chi

    from pipeline.stages.identify.ekf import CHI3_MEDIAN

    # SIM300 takes the upper-case name for a literal; it is the value under test, approx() the expected side.
    assert CHI3_MEDIAN == pytest.approx(chi(3).median(), rel=1e-12)  # noqa: SIM300


def test_adaptive_gates_follow_the_noise_and_ignore_a_minority_of_ghosts(rng: np.random.Generator) -> None:
    from pipeline.stages.identify.ekf import adaptive_gates

    offsets = np.array([0, 4000, 8000, 8000 + 100])
    d2 = np.empty((8100, 10))
    d2[:4000] = np.sum(rng.normal(0.0, 1.0, (4000, 10, 3)) ** 2, axis=-1)  # camera noise, 1 mm
    d2[4000:8000] = np.sum(rng.normal(0.0, 6.0, (4000, 10, 3)) ** 2, axis=-1)  # skin markers, 6 mm
    d2[4000:8000, :3] = 80.0**2  # three of ten markers far off for the whole trial
    d2[8000:] = np.nan  # a trial with nothing visible
    gates = adaptive_gates(d2, offsets, floor_mm=15.0, n_sigma=5.0)
    assert gates[0] == 15.0 and gates[2] == 15.0  # 5 sigma = 5 mm < the floor; no data: the floor
    # the median of the pooled distances sits among the good markers: the gate follows their 6 mm, not the ghosts
    assert 5.0 * 6.0 < gates[1] < 5.0 * 6.0 * 1.5 and gates[1] < 80.0
    assert adaptive_gates(d2[:4000], offsets[:2], floor_mm=2.0, n_sigma=5.0)[0] == pytest.approx(5.0, rel=0.05)


@pytest.mark.parametrize("damage", ["upper_arm_ghost", "three_forearm_ghosts", "labels_swapped_between_supports"])
def test_the_initial_fit_is_not_pulled_by_ghosts_in_the_first_frames(model, damage: str) -> None:
    rng = np.random.default_rng(7)
    params = subject_params(rng)
    chain = MarkerChain.from_model(model, params)
    trials = [make_trial(rng, model, params, (1, t, 1), n_frames=100, occlusion=0.0) for t in range(1, 5)]
    y, q, offsets = stacked(trials)
    a = offsets[2]
    upper, fore = np.arange(16)[model.support_slices["upper_arm"]], np.arange(16)[model.support_slices["forearm"]]
    if damage == "upper_arm_ghost":
        y[a:a + 10, upper[0]] += [150.0, -80.0, 60.0]
    elif damage == "three_forearm_ghosts":
        y[a:a + 10, fore[:3]] += [80.0, -80.0, 60.0]
    else:
        y[a:a + 10, fore[:2]] = y[a:a + 10, upper[:2]]
    s = settings()
    plain, _ = initial_states(y, offsets, chain, s.limits, 5)
    robust, rms = initial_states(y, offsets, chain, s.limits, 5, restart_ratio=1.5, trim_mm=15.0, trim_sigmas=5.0)
    truth = q[offsets[:-1] + 2]
    assert np.degrees(np.abs(plain[2] - truth[2])).max() > 10.0  # the plain fit is pulled ...
    assert np.degrees(np.abs(robust[2] - truth[2])).max() < 1.0  # ... the robust one is not
    assert rms[2] < 5.0
    # clean trials keep the plain fit (no sample beyond the floor: nothing refitted)
    assert_array_equal(robust[[0, 1, 3]], plain[[0, 1, 3]])


def test_a_start_in_the_wrong_basin_is_refitted_from_other_starts(subject, monkeypatch) -> None:
    """The closed-form guess forced far off: the restart from the other trials' fits recovers the pose."""
    import pipeline.stages.identify.ekf as ekf

    _, chain, trials = subject
    y, q, offsets = stacked(trials[:4])
    s = settings()
    honest = ekf.pose_from_supports

    def misled(markers, chain_, lo, hi):
        guess = honest(markers, chain_, lo, hi)
        guess[1] = lo  # every joint of trial 2 at its lower limit
        return guess

    monkeypatch.setattr(ekf, "pose_from_supports", misled)
    stuck, stuck_rms = ekf.initial_states(y, offsets, chain, s.limits, 5)
    found, rms = ekf.initial_states(y, offsets, chain, s.limits, 5, restart_ratio=1.5)
    truth = q[offsets[:-1] + 2]
    assert stuck_rms[1] > 20.0 and np.degrees(np.abs(stuck[1] - truth[1])).max() > 10.0
    assert rms[1] < 5.0 and np.degrees(np.abs(found[1] - truth[1])).max() < 1.0


def test_camera_noise_keeps_the_fixed_gate_and_its_result(subject) -> None:
    """On data with ~0.5 mm noise the adapted gate stays at its floor: one pass, the fixed gate's angles."""
    from pipeline.stages.identify.ekf import identify_batch

    _, chain, trials = subject
    y, _, offsets = stacked(trials)
    s = settings()
    x0, _ = initial_states(y, offsets, chain, s.limits, 5)
    fixed = run_ekf(y, offsets, chain, s.options, s.limits, x0)
    adapted, d2 = identify_batch(y, offsets, chain, s.options, s.limits, x0)
    assert_array_equal(adapted.gate_mm, np.full(len(trials), 15.0))
    assert_array_equal(adapted.q_rad, fixed.q_rad)
    assert d2.shape == y.shape[:2] and np.array_equal(np.isnan(d2), np.isnan(y[..., 0]))


def test_skin_marker_noise_raises_the_gate_and_keeps_the_samples(subject, rng: np.random.Generator) -> None:
    """Noise of 5 mm per coordinate (residuals of ~8 mm, as a sliding skin-marker set shows) under a 15 mm gate.

    The fixed gate cuts a large share, the adapted one almost none.
    """
    from pipeline.stages.identify.ekf import identify_batch

    _, chain, trials = subject
    y, q, offsets = stacked(trials[:2])
    noisy = y + rng.normal(0.0, 5.0, y.shape)
    s = settings(measurement_std_mm=5.0)
    x0, _ = initial_states(noisy, offsets, chain, s.limits, 5)
    fixed = run_ekf(noisy, offsets, chain, s.options, s.limits, x0)
    adapted, _ = identify_batch(noisy, offsets, chain, s.options, s.limits, x0)
    visible = np.isfinite(noisy[..., 0]).sum()
    assert fixed.n_gated.sum() > 0.02 * visible
    assert adapted.n_gated.sum() < 0.005 * visible and np.all(adapted.gate_mm > 20.0)
    assert np.all(rmse_deg(adapted.q_rad, q) <= rmse_deg(fixed.q_rad, q) + 0.05)
