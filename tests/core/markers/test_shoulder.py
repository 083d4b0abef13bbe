"""A moving shoulder (pipeline.core.markers.shoulder).

Cluster tracking, and calibrate/identify with a known base translation.
"""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from pipeline.config.arm import ArmConfig
from pipeline.config.calibrate import CalibrateConfig
from pipeline.config.identify import IdentifyConfig
from pipeline.core.markers.models import NOMINAL_PARAMS, RigidSupportMarkerModel
from pipeline.core.markers.shoulder import BaseMotion, ShoulderCluster, markers_for_chain, track_cluster
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.calibrate.subject import calibrate_markers
from pipeline.stages.identify.identification import identify_markers
from testkit.arm_synthetic import subject_params, trajectory

LAYOUT = np.array([[150.0, -60.0, 40.0], [190.0, -75.0, 35.0], [170.0, -30.0, 30.0], [160.0, -55.0, 60.0]])


def moved_cluster(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The cluster turned and shifted frame by frame: markers (n, 4, 3) and its centre's displacement (n, 3)."""
    R = Rotation.from_rotvec(rng.normal(0.0, 0.3, (n, 3))).as_matrix()
    o = rng.normal(0.0, 15.0, (n, 3))
    markers = np.einsum("nij,mj->nmi", R, LAYOUT) + o[:, None]
    return markers, markers.mean(axis=1) - LAYOUT.mean(axis=0)


def test_the_base_follows_the_cluster_centre(rng: np.random.Generator) -> None:
    markers, shift = moved_cluster(40, rng)
    markers[5, 0] = np.nan  # one marker hidden: the rigid fit still places the centre
    motion = track_cluster(markers, ShoulderCluster(tuple("abcd"), LAYOUT), max_gap_frames=0)
    assert motion.ok.all() and not motion.bridged.any()
    assert_allclose(motion.offset_mm, shift, atol=1e-9)
    assert_allclose(track_cluster(LAYOUT[None], ShoulderCluster(tuple("abcd"), LAYOUT), 0).offset_mm, 0.0, atol=1e-12)


def test_short_gaps_are_bridged_and_long_ones_leave_no_base(rng: np.random.Generator) -> None:
    markers, shift = moved_cluster(60, rng)
    markers[10:13, :2] = np.nan  # two of four left for 3 frames: bridged
    markers[30:50, :] = np.nan  # 20 frames: too long
    motion = track_cluster(markers, ShoulderCluster(tuple("abcd"), LAYOUT), max_gap_frames=5)
    assert motion.bridged[10:13].all() and motion.ok[10:13].all()
    assert not motion.ok[30:50].any() and np.all(motion.offset_mm[30:50] == 0.0)
    assert_allclose(motion.offset_mm[9], shift[9], atol=1e-9)
    y = rng.normal(0.0, 100.0, (60, 5, 3))
    assert_allclose(markers_for_chain(y, motion), y - motion.offset_mm[:, None, :])
    assert markers_for_chain(y, None) is y


def subject_with_moving_shoulder(rng: np.random.Generator, model, params, n_trials: int = 6, n_frames: int = 200):
    """Markers of a chain whose base is translated by a known b_k (up to 25 mm), trials stacked."""
    q = np.concatenate([trajectory(rng, n_frames) for _ in range(n_trials)])
    phase = 1.7 * np.arange(len(q)) / 100.0  # rad: 1.7 rad/s, no alias with the calibration frames' spacing
    offset = np.stack([12.0 + 10.0 * np.sin(phase), 4.0 * np.cos(phase), 15.0 * np.sin(0.5 * phase) ** 2], axis=1)
    markers = model.predict(q, params) + offset[:, None, :] + rng.normal(0.0, 0.3, (len(q), model.n_markers, 3))
    n = len(q)
    data = SubjectMarkers(
        subject=1, keys=[TrialKey(1, t + 1, 1) for t in range(n_trials)],
        time_s=[np.arange(n_frames) / 100.0] * n_trials, markers_mm=markers,
        offsets=np.arange(0, n + 1, n_frames, dtype=np.int64), chest_ok=np.ones(n, bool),
        chest_interpolated=np.zeros(n, bool), chest_outliers=np.zeros(n_trials, np.int64),
        base_motion=BaseMotion(offset_mm=offset, ok=np.ones(n, bool), bridged=np.zeros(n, bool)),
    )
    return q, data


def test_calibrate_and_identify_take_the_base_translation_as_a_known_input(rng: np.random.Generator) -> None:
    """With b_k given, eq. 1 finds the true parameters (t: the centre at b = 0) and the EKF the true angles;
    the same markers read with a fixed shoulder fit worse and give worse angles."""
    model = RigidSupportMarkerModel()
    params = subject_params(rng)
    q, data = subject_with_moving_shoulder(rng, model, params)
    arm = ArmConfig()
    settings = CalibrateConfig(initial_params=NOMINAL_PARAMS.tolist(), max_residual_mm=5.0)
    calibration = calibrate_markers(1, model, data, settings, arm, seed=0)
    row = calibration.row
    assert row is not None and row.residual_rms_mm < 1.0
    assert np.all(np.abs(row.params[:2] - params[:2]) < 2.0)  # bone lengths
    assert np.linalg.norm(row.params[2:5] - params[2:5]) < 3.0  # shoulder centre at b = 0
    # What the recording shows at the calibration frames: the measured markers and the model plus b_k.
    predicted = model.predict(calibration.q_rad, row.params) + calibration.base_offset_mm[:, None, :]
    assert np.sqrt(np.mean(np.sum((predicted - calibration.frames_mm) ** 2, axis=-1))) < 1.0
    out = identify_markers(1, model, data, row.params, IdentifyConfig(), arm.limits_rad(),
                           frozenset({TrialKey(1, 1, 1)}))
    assert not out.rejected
    err = np.degrees(np.abs(out.joints.q_rad - q))
    assert np.median(err) < 0.5 and np.percentile(err, 99) < 3.0
    logged = out.logged[0]
    assert np.sqrt(np.nanmean(np.sum((logged.predicted_mm - logged.markers_mm) ** 2, axis=-1))) < 1.5

    fixed = SubjectMarkers(**{**data.__dict__, "base_motion": None})
    calibration_fixed = calibrate_markers(1, model, fixed, settings, arm, seed=0)
    assert calibration_fixed.base_offset_mm is None
    assert calibration_fixed.row.residual_rms_mm > 2.0 * row.residual_rms_mm
    out_fixed = identify_markers(1, model, fixed, calibration_fixed.row.params, IdentifyConfig(), arm.limits_rad(),
                                 frozenset())
    kept = np.repeat([k in out_fixed.joints.keys for k in data.keys], np.diff(data.offsets))
    err_fixed = np.degrees(np.abs(out_fixed.joints.q_rad - q[kept]))
    assert np.median(err_fixed) > 2.0 * np.median(err)


def test_one_acromion_marker_gives_its_displacement_and_bridges_gaps(rng: np.random.Generator) -> None:
    """With one marker, b_k is the marker's displacement from its static place; short gaps are interpolated."""
    static = np.array([[180.0, -60.0, 10.0]])
    shift = np.column_stack([np.linspace(0.0, 30.0, 50), 5.0 * np.sin(np.arange(50) / 5.0), np.zeros(50)])
    markers = (static + shift)[:, None, :]
    markers[20:23] = np.nan
    markers[40:] = np.nan
    motion = track_cluster(markers, ShoulderCluster(("RAC",), static), max_gap_frames=5)
    assert_allclose(motion.offset_mm[:20], shift[:20], atol=1e-9)
    assert motion.bridged[20:23].all() and motion.ok[:40].all()
    assert_allclose(motion.offset_mm[20:23], shift[19] + (shift[23] - shift[19]) * np.arange(1, 4)[:, None] / 4,
                    atol=1e-9)
    assert not motion.ok[40:].any() and np.all(motion.offset_mm[40:] == 0.0)  # 10 frames: too long
