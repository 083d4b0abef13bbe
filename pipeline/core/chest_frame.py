"""Arm markers in the chest-plate frame (issue 3, item 1).

The chest plate is a rigid support of four markers with a known layout
(:data:`pipeline.core.markers.CHEST_LAYOUT_MM`); a per-frame rigid fit
(Kabsch/SVD, :func:`pipeline.core.markers.kabsch_frames`) gives the plate's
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
from numba import njit
from scipy.spatial.transform import Rotation, Slerp

from pipeline.core.types import FloatArray
from pipeline.core.markers import CHEST_LAYOUT_MM, kabsch_frames


@njit(cache=True)
def _polar_rotations(X, W, R_out, o_out, ok_out):
    """Rigid fits of a layout to each frame through the polar decomposition.

    For each frame the cross-covariance ``A = sum w (y - y_mean)(x - x_mean)^T``
    has the Kabsch rotation as its orthogonal polar factor when ``det A > 0``
    (the generic case for a non-coplanar layout); the scaled Newton iteration
    ``A <- (g A + A^-T / g) / 2`` finds it in a handful of 3x3 steps, far
    cheaper than a batched LAPACK SVD. ``ok_out`` is 1 for a fitted frame,
    -1 for one with fewer than three markers (no fit) and 0 where
    ``det A <= 0``: those few are left to the SVD path.

    X : (n, m, 3) observed markers (NaN missing); W : (m, 3) layout.
    """
    n, m = X.shape[0], X.shape[1]
    A = np.empty((3, 3))
    C = np.empty((3, 3))
    ym = np.empty(3)
    xm = np.empty(3)
    for k in range(n):
        cnt = 0
        for i in range(3):
            ym[i] = 0.0
            xm[i] = 0.0
        for j in range(m):
            if np.isfinite(X[k, j, 0]) and np.isfinite(X[k, j, 1]) and np.isfinite(X[k, j, 2]):
                cnt += 1
                for i in range(3):
                    ym[i] += X[k, j, i]
                    xm[i] += W[j, i]
        ok_out[k] = -1  # too few markers: no fit (NaN)
        if cnt < 3:
            continue
        ok_out[k] = 0  # left to the SVD path unless the iteration succeeds
        for i in range(3):
            ym[i] /= cnt
            xm[i] /= cnt
        for a in range(3):
            for b in range(3):
                A[a, b] = 0.0
        for j in range(m):
            if np.isfinite(X[k, j, 0]) and np.isfinite(X[k, j, 1]) and np.isfinite(X[k, j, 2]):
                for a in range(3):
                    da = X[k, j, a] - ym[a]
                    for b in range(3):
                        A[a, b] += da * (W[j, b] - xm[b])
        good = False
        for _it in range(30):
            C[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
            C[0, 1] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
            C[0, 2] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
            C[1, 0] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
            C[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
            C[1, 2] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
            C[2, 0] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
            C[2, 1] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
            C[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
            det = A[0, 0] * C[0, 0] + A[0, 1] * C[0, 1] + A[0, 2] * C[0, 2]
            if not det > 0.0:
                break
            na = 0.0
            nc = 0.0
            for a in range(3):
                for b in range(3):
                    na += A[a, b] * A[a, b]
                    nc += C[a, b] * C[a, b]
            # A^-T = C / det; scaling g = sqrt(|A^-1| / |A|) speeds up convergence.
            g = np.sqrt(np.sqrt(nc) / det / np.sqrt(na))
            change = 0.0
            for a in range(3):
                for b in range(3):
                    v = 0.5 * (g * A[a, b] + C[a, b] / (det * g))
                    change += (v - A[a, b]) ** 2
                    A[a, b] = v
            if change < 1e-24:
                good = True
                break
        if not good:
            continue
        ok_out[k] = 1
        for a in range(3):
            s = ym[a]
            for b in range(3):
                R_out[k, a, b] = A[a, b]
                s -= A[a, b] * xm[b]
            o_out[k, a] = s


def fast_kabsch_frames(markers_mm: FloatArray, layout_mm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Same result as :func:`pipeline.core.markers.kabsch_frames`, compiled.

    The polar-decomposition kernel handles the generic frames; the few it
    declines (reflection-prone or degenerate) go through the SVD version.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
    layout_mm : array, shape (m, 3)

    Returns
    -------
    R : array, shape (n, 3, 3); o_mm : array, shape (n, 3)
        NaN where fewer than three markers are visible.
    """
    X = np.ascontiguousarray(markers_mm, dtype=float)
    n = len(X)
    R = np.full((n, 3, 3), np.nan)
    o = np.full((n, 3), np.nan)
    ok = np.zeros(n, dtype=np.int8)
    if n:
        _polar_rotations(X, np.ascontiguousarray(layout_mm, dtype=float), R, o, ok)
    rest = np.flatnonzero(ok == 0)
    if len(rest):
        R[rest], o[rest] = kabsch_frames(X[rest], layout_mm)
    return R, o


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


@njit(cache=True)
def _layout_distances(chest, layout, R, o, out):
    """out[k, j] = |chest[k, j] - (R[k] layout[j] + o[k])| (NaN propagates)."""
    for k in range(chest.shape[0]):
        for j in range(chest.shape[1]):
            s = 0.0
            for a in range(3):
                v = chest[k, j, a] - o[k, a] - R[k, a, 0] * layout[j, 0] - R[k, a, 1] * layout[j, 1] - R[k, a, 2] * layout[j, 2]
                s += v * v
            out[k, j] = np.sqrt(s)


@njit(cache=True)
def _to_body(points, R, o, out):
    """out[k, j] = R[k]^T (points[k, j] - o[k]) (NaN propagates)."""
    for k in range(points.shape[0]):
        for j in range(points.shape[1]):
            d0 = points[k, j, 0] - o[k, 0]
            d1 = points[k, j, 1] - o[k, 1]
            d2 = points[k, j, 2] - o[k, 2]
            for a in range(3):
                out[k, j, a] = R[k, 0, a] * d0 + R[k, 1, a] * d1 + R[k, 2, a] * d2


def _fit_residuals(chest_mm: FloatArray, layout_mm: FloatArray, R: FloatArray, o: FloatArray) -> FloatArray:
    """Distance of each chest marker to the fitted layout, shape (n, m)."""
    out = np.empty(chest_mm.shape[:2])
    _layout_distances(np.ascontiguousarray(chest_mm), np.ascontiguousarray(layout_mm, dtype=float), R, o, out)
    return out


def to_chest_frame(points_mm: FloatArray, R: FloatArray, o_mm: FloatArray) -> FloatArray:
    """Compiled :func:`pipeline.core.markers.to_body_frame`: ``R^T (x - o)``, shape (n, m, 3)."""
    points = np.ascontiguousarray(points_mm, dtype=float)
    out = np.empty_like(points)
    _to_body(points, np.ascontiguousarray(R), np.ascontiguousarray(o_mm), out)
    return out


def moving_average(x: FloatArray, window: int) -> FloatArray:
    """Centred, NaN-aware moving average along axis 0 (edges use the part of the window inside).

    Parameters
    ----------
    x : array, shape (n, ...)
    window : int
        Odd number of samples.
    """
    n = len(x)
    if window <= 1 or n == 0:
        return x.copy()
    finite = np.isfinite(x)
    csum = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(np.where(finite, x, 0.0), axis=0)])
    ccount = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(finite, axis=0)])
    half = window // 2
    hi = np.minimum(np.arange(n) + half + 1, n)
    lo = np.maximum(np.arange(n) - half, 0)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (csum[hi] - csum[lo]) / count
    return np.where(finite, out, np.nan)  # keep gaps as gaps


def bridge_pose_gaps(R: FloatArray, o_mm: FloatArray, max_gap_frames: int) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Fill runs of missing poses (NaN) up to ``max_gap_frames`` long.

    Inside a trial the rotation is slerped and the origin interpolated
    linearly between the poses on either side; a run at a trial's start or
    end holds the nearest pose.

    Parameters
    ----------
    R : array, shape (n, 3, 3)
        Rotations, NaN where missing.
    o_mm : array, shape (n, 3)
    max_gap_frames : int
        Longest run to fill (0: none).

    Returns
    -------
    R, o_mm : arrays, the filled poses (copies)
    filled : bool array, shape (n,)
    """
    R, o_mm = R.copy(), o_mm.copy()
    missing = ~np.all(np.isfinite(R), axis=(1, 2))
    filled = np.zeros(len(R), dtype=bool)
    if max_gap_frames <= 0 or not missing.any() or missing.all():
        return R, o_mm, filled
    edges = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    good = np.flatnonzero(~missing)
    for a, b in zip(starts, stops):
        if b - a > max_gap_frames:
            continue
        frames = np.arange(a, b)
        if a == 0 or b == len(R):
            nearest = good[0] if a == 0 else good[-1]
            R[frames], o_mm[frames] = R[nearest], o_mm[nearest]
        else:
            ends = Rotation.from_matrix(R[[a - 1, b]])
            R[frames] = Slerp([a - 1, b], ends)(frames).as_matrix()
            w = ((frames - (a - 1)) / (b - (a - 1)))[:, None]
            o_mm[frames] = (1 - w) * o_mm[a - 1] + w * o_mm[b]
        filled[frames] = True
    return R, o_mm, filled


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
