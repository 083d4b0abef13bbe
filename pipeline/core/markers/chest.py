"""Arm markers in the chest-plate frame.

The chest plate is a rigid support of four markers with a known layout
(:data:`pipeline.core.markers.models.CHEST_LAYOUT_MM`); a per-frame rigid fit
(Kabsch/SVD, :func:`pipeline.core.markers.rigid.kabsch_frames`) gives the plate's
pose in the lab, and the arm markers are expressed in it, so trunk motion does
not leak into the joint angles.

A chest marker whose distance to the fitted layout exceeds ``outlier_mm``
(a ghost or swap) is dropped and the frame refitted, provided three markers
remain. A frame with fewer than three good chest markers has no fit of its
own; the trunk moves slowly, so runs of such frames up to ``max_gap_frames``
long take a pose interpolated between the fits on either side (slerp of the
rotation, linear origin; held at a trial's ends) and are reported as
interpolated. Longer runs have no reference frame: their arm markers become
NaN (missing) and the frames are reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.markers.models import CHEST_LAYOUT_MM
from pipeline.core.markers.rigid import bridge_pose_gaps, fast_kabsch_frames, moving_average, to_chest_frame
from pipeline.core.vocabulary.compiled import cached_njit
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class ChestFit:
    """Quality of the per-frame chest-plate fit.

    Attributes
    ----------
    ok : array of bool, shape (n,)
        The frame has a reference frame (a fit of at least three good chest
        markers, or one interpolated across a short gap).
    interpolated : array of bool, shape (n,)
        The frame's pose was interpolated across a gap of the plate's markers.
    n_markers : array of int, shape (n,)
        Chest markers used.
    rms_mm : array, shape (n,)
        RMS distance of the used chest markers to the fitted layout (NaN if not ok).
    n_outliers : int
        Chest marker samples dropped as outliers.
    """

    ok: np.ndarray
    interpolated: np.ndarray
    n_markers: np.ndarray
    rms_mm: FloatArray
    n_outliers: int


@cached_njit
def _layout_distances(chest: FloatArray, layout: FloatArray, R: FloatArray, o: FloatArray, out: FloatArray) -> None:
    """out[k, j] = |chest[k, j] - (R[k] layout[j] + o[k])| (NaN propagates)."""
    for k in range(chest.shape[0]):
        for j in range(chest.shape[1]):
            s = 0.0
            for a in range(3):
                v = (chest[k, j, a] - o[k, a]
                     - R[k, a, 0] * layout[j, 0] - R[k, a, 1] * layout[j, 1] - R[k, a, 2] * layout[j, 2])
                s += v * v
            out[k, j] = np.sqrt(s)


def _fit_residuals(chest_mm: FloatArray, layout_mm: FloatArray, R: FloatArray, o: FloatArray) -> FloatArray:
    """Distance of each chest marker to the fitted layout, shape (n, m)."""
    out = np.empty(chest_mm.shape[:2])
    _layout_distances(np.ascontiguousarray(chest_mm), np.ascontiguousarray(layout_mm, dtype=float), R, o, out)
    return out


def arm_in_chest_frame(
    arm_lab_mm: FloatArray,
    chest_lab_mm: FloatArray,
    layout_mm: FloatArray = CHEST_LAYOUT_MM,
    outlier_mm: float = 10.0,
    smooth_frames: int = 1,
    max_gap_frames: int = 0,
) -> tuple[FloatArray, ChestFit]:
    """Express lab-frame arm markers in each frame's chest-plate frame.

    Parameters
    ----------
    arm_lab_mm : array, shape (n, m_arm, 3)
        Arm markers in the lab frame, NaN where occluded.
    chest_lab_mm : array, shape (n, m_chest, 3)
        Chest markers in the lab frame (``layout_mm`` order), NaN where occluded.
    layout_mm : array, shape (m_chest, 3)
        The chest plate's marker layout in its own frame.
    outlier_mm : float
        A chest marker further than this from the fitted layout is dropped.
    smooth_frames : int
        If above 1, the (cleaned) chest markers are averaged over this many
        frames before the final fit. The plate is rigid and the trunk moves
        slowly, so this cuts the plate's pose noise, which otherwise reaches
        every joint angle (a 0.5 mm marker noise on an 80 mm plate tilts the
        frame by ~0.3 deg); it assumes no trunk motion faster than the window.
    max_gap_frames : int
        Frames without a fit in runs up to this long get an interpolated
        pose (:func:`bridge_pose_gaps`); 0 leaves them without a frame.

    Returns
    -------
    arm_chest_mm : array, shape (n, m_arm, 3)
        Arm markers in the chest-plate frame; NaN where occluded or where the
        frame has no chest fit.
    fit : ChestFit
    """
    chest = np.array(chest_lab_mm, dtype=float)
    R, o = fast_kabsch_frames(chest, layout_mm)
    n_outliers = 0
    if np.isfinite(outlier_mm):
        with np.errstate(invalid="ignore"):
            dist = _fit_residuals(chest, layout_mm, R, o)
        visible = np.all(np.isfinite(chest), axis=-1)
        # Only drop a marker when three remain; with exactly three the fit
        # cannot tell which one is wrong, and a bad fit shows in rms_mm.
        bad = (dist > outlier_mm) & (visible.sum(axis=1, keepdims=True) >= 4)
        # Drop only the worst marker per frame: one ghost spreads error over the others.
        worst = np.zeros_like(bad)
        rows = np.flatnonzero(bad.any(axis=1))
        if len(rows):
            worst[rows, np.nanargmax(np.where(bad[rows], dist[rows], -np.inf), axis=1)] = True
            chest[worst] = np.nan
            n_outliers = int(worst.sum())
            R_re, o_re = fast_kabsch_frames(chest[rows], layout_mm)
            R[rows], o[rows] = R_re, o_re
    if smooth_frames > 1:
        R, o = fast_kabsch_frames(moving_average(chest, int(smooth_frames) | 1), layout_mm)
    R, o, interpolated = bridge_pose_gaps(R, o, int(max_gap_frames))
    ok = np.all(np.isfinite(R), axis=(1, 2))
    n_used = np.all(np.isfinite(chest), axis=-1).sum(axis=1)
    with np.errstate(invalid="ignore"):
        dist = _fit_residuals(chest, layout_mm, R, o)
        finite = np.isfinite(dist)
        rms = np.sqrt(np.where(finite, dist**2, 0.0).sum(axis=1) / np.maximum(finite.sum(axis=1), 1))
    rms = np.where(ok, rms, np.nan)
    arm = to_chest_frame(arm_lab_mm, R, o)  # NaN rows (no chest fit) stay NaN
    return arm, ChestFit(ok=ok, interpolated=interpolated, n_markers=n_used, rms_mm=rms, n_outliers=n_outliers)
