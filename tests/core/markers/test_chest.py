"""Arm markers in the chest-plate frame (pipeline.core.markers.chest)."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.core.arm.chain import axis_rotation
from pipeline.core.markers.chest import arm_in_chest_frame
from pipeline.core.markers.models import CHEST_LAYOUT_MM
from pipeline.core.markers.rigid import fast_kabsch_frames, kabsch_frames, moving_average


def moving_plate(rng: np.random.Generator, n: int, noise_mm: float):
    R = (axis_rotation(2, rng.uniform(-3, 3, n)) @ axis_rotation(0, rng.uniform(-1, 1, n))
         @ axis_rotation(1, rng.uniform(-1, 1, n)))
    o = rng.normal(0.0, 500.0, (n, 3))
    chest = np.einsum("nij,mj->nmi", R, CHEST_LAYOUT_MM) + o[:, None] + rng.normal(0.0, noise_mm, (n, 4, 3))
    return R, o, chest


def test_compiled_fit_equals_the_core_svd_fit(rng) -> None:
    _, _, chest = moving_plate(rng, 500, 0.5)
    chest[::7, 1] = np.nan  # three markers left
    chest[::11, :2] = np.nan  # two left: no fit
    R1, o1 = fast_kabsch_frames(chest, CHEST_LAYOUT_MM)
    R2, o2 = kabsch_frames(chest, CHEST_LAYOUT_MM)
    assert_array_equal(np.isnan(R1), np.isnan(R2))
    assert_allclose(R1[np.isfinite(R1)], R2[np.isfinite(R2)], atol=1e-10)
    assert_allclose(o1[np.isfinite(o1)], o2[np.isfinite(o2)], atol=1e-8)


def test_arm_markers_come_back_in_the_plate_frame(rng) -> None:
    R, o, chest = moving_plate(rng, 200, 0.0)
    arm_body = rng.normal(0.0, 300.0, (200, 16, 3))
    arm_lab = np.einsum("nij,nmj->nmi", R, arm_body) + o[:, None]
    arm_lab[5, 3] = np.nan
    chest[9, :2] = np.nan  # this frame has no reference frame
    arm, fit = arm_in_chest_frame(arm_lab, chest)
    assert not fit.ok[9] and np.all(np.isnan(arm[9]))
    assert np.isnan(arm[5, 3]).all()
    good = np.all(np.isfinite(arm), axis=-1)
    assert_allclose(arm[good], arm_body[good], atol=1e-8)


def test_a_chest_ghost_is_dropped(rng) -> None:
    R, o, chest = moving_plate(rng, 100, 0.3)
    point = o[:, None, :] + 200.0  # an arm marker 350 mm from the plate
    truth = np.einsum("nji,nj->ni", R, point[:, 0] - o)[:, None]
    chest[40:50, 2] += [30.0, 0.0, -20.0]
    arm, fit = arm_in_chest_frame(point, chest)
    kept, _ = arm_in_chest_frame(point, chest, outlier_mm=np.inf)
    assert fit.n_outliers == 10
    err = np.linalg.norm(arm - truth, axis=-1)[40:50]
    err_kept = np.linalg.norm(kept - truth, axis=-1)[40:50]
    assert err.max() < 10.0  # three noisy plate markers, 350 mm away
    assert err_kept.min() > 12.0 and err_kept.mean() > 4 * err.mean()


def test_moving_average_keeps_gaps_and_edges() -> None:
    x = np.arange(10.0)[:, None]
    x[4] = np.nan
    out = moving_average(x, 3)
    assert np.isnan(out[4, 0])
    assert_allclose(out[[0, 1, 3, 5, 9], 0], [0.5, 1.0, 2.5, 5.5, 8.5])


def test_short_gaps_of_the_plate_are_bridged_long_ones_are_not() -> None:
    from scipy.spatial.transform import Rotation

    from pipeline.core.markers.rigid import bridge_pose_gaps

    n = 200
    angles = np.linspace(0.0, 0.2, n)
    R = Rotation.from_euler("z", angles[:, None]).as_matrix()
    o = np.stack([np.linspace(0, 20, n), np.zeros(n), np.full(n, 1000.0)], axis=1)
    R_gappy, o_gappy = R.copy(), o.copy()
    for a, b in ((0, 5), (50, 80), (120, 190)):
        R_gappy[a:b], o_gappy[a:b] = np.nan, np.nan
    R_f, o_f, filled = bridge_pose_gaps(R_gappy, o_gappy, max_gap_frames=40)
    assert filled[:5].all() and filled[50:80].all() and not filled[120:190].any()
    np.testing.assert_allclose(R_f[50:80], R[50:80], atol=1e-12)  # slerp of a uniform turn is exact
    np.testing.assert_allclose(o_f[50:80], o[50:80], atol=1e-9)
    np.testing.assert_allclose(R_f[:5], np.broadcast_to(R[5], (5, 3, 3)))  # held at the trial's start
    assert np.isnan(R_f[120:190]).all()
    assert not bridge_pose_gaps(R_gappy, o_gappy, 0)[2].any()


def test_arm_markers_stay_usable_while_the_plate_is_hidden_briefly(rng: np.random.Generator) -> None:
    n = 120
    chest = np.broadcast_to(CHEST_LAYOUT_MM + np.array([0.0, 0.0, 1200.0]), (n, 4, 3)).copy()
    arm = np.broadcast_to(np.array([[300.0, 400.0, 900.0]]), (n, 1, 3)).copy()
    chest[40:60, :2] = np.nan  # two of four plate markers hidden for 20 frames
    bridged, fit = arm_in_chest_frame(arm, chest, max_gap_frames=30)
    assert fit.ok.all() and fit.interpolated[40:60].all() and fit.interpolated.sum() == 20
    np.testing.assert_allclose(bridged[40:60], bridged[:20])
    unbridged, fit0 = arm_in_chest_frame(arm, chest, max_gap_frames=0)
    assert np.isnan(unbridged[40:60]).all() and not fit0.ok[40:60].any()
