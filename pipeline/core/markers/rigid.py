"""Rigid bodies tracked by markers: per-frame pose fits, points in a body's frame, pose gaps bridged.

A rigid body (a marker support, a skin-marker cluster, the chest plate or the
trunk) has a marker layout in its own frame; :func:`kabsch_frames` fits that
layout to each frame's visible markers (Kabsch/SVD), :func:`fast_kabsch_frames`
is the same fit compiled, :func:`to_body_frame` / :func:`to_chest_frame`
express lab points in the fitted frames, and :func:`bridge_pose_gaps` fills
short runs of frames without a fit.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from pipeline.core.vocabulary.compiled import cached_njit
from pipeline.core.vocabulary.types import BoolArray, FloatArray


def kabsch_frames(markers_mm: FloatArray, layout_mm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rigid fit of a marker layout to each frame's observed markers (Kabsch/SVD).

    Missing samples (NaN) drop out of that frame's fit; a frame with fewer than
    three visible markers gets NaN.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        Observed positions (lab frame) of the m layout markers.
    layout_mm : array, shape (m, 3)
        The same markers in the rigid body's own frame.

    Returns
    -------
    R : array, shape (n, 3, 3)
        Body-to-lab rotations, ``x_lab = R x_body + o``.
    o_mm : array, shape (n, 3)
        Body origin in the lab frame.
    """
    markers_mm = np.asarray(markers_mm, dtype=float)
    visible = np.all(np.isfinite(markers_mm), axis=-1)  # (n, m)
    w = visible.astype(float)
    count = w.sum(axis=1)
    Y = np.where(visible[..., None], markers_mm, 0.0)
    X = np.broadcast_to(layout_mm, markers_mm.shape) * w[..., None]
    safe = np.maximum(count, 1.0)[:, None]
    y_mean = Y.sum(axis=1) / safe
    x_mean = X.sum(axis=1) / safe
    Yc = (Y - y_mean[:, None]) * w[..., None]
    Xc = (X - x_mean[:, None]) * w[..., None]
    H = np.einsum("nmi,nmj->nij", Xc, Yc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", Vt.transpose(0, 2, 1), U.transpose(0, 2, 1))))
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = Vt.transpose(0, 2, 1) @ D @ U.transpose(0, 2, 1)
    o = y_mean - np.einsum("nij,nj->ni", R, x_mean)
    bad = count < 3
    R[bad] = np.nan
    o[bad] = np.nan
    return R, o


def to_body_frame(points_mm: FloatArray, R: FloatArray, o_mm: FloatArray) -> FloatArray:
    """Express lab-frame points in a moving body frame.

    Parameters
    ----------
    points_mm : array, shape (n, m, 3)
    R : array, shape (n, 3, 3)
        Body-to-lab rotations.
    o_mm : array, shape (n, 3)
        Body origins in the lab frame.

    Returns
    -------
    array, shape (n, m, 3)
        ``R^T (x - o)`` per frame.
    """
    body: FloatArray = np.einsum("nji,nmj->nmi", R, points_mm - o_mm[:, None, :])
    return body


@cached_njit
def _polar_rotations(X: FloatArray, W: FloatArray, R_out: FloatArray, o_out: FloatArray,
                     ok_out: np.ndarray) -> None:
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
    """Same result as :func:`pipeline.core.markers.rigid.kabsch_frames`, compiled.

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


@cached_njit
def _to_body(points: FloatArray, R: FloatArray, o: FloatArray, out: FloatArray) -> None:
    """out[k, j] = R[k]^T (points[k, j] - o[k]) (NaN propagates)."""
    for k in range(points.shape[0]):
        for j in range(points.shape[1]):
            d0 = points[k, j, 0] - o[k, 0]
            d1 = points[k, j, 1] - o[k, 1]
            d2 = points[k, j, 2] - o[k, 2]
            for a in range(3):
                out[k, j, a] = R[k, 0, a] * d0 + R[k, 1, a] * d1 + R[k, 2, a] * d2


def to_chest_frame(points_mm: FloatArray, R: FloatArray, o_mm: FloatArray) -> FloatArray:
    """Compiled :func:`pipeline.core.markers.rigid.to_body_frame`: ``R^T (x - o)``, shape (n, m, 3)."""
    points = np.ascontiguousarray(points_mm, dtype=float)
    out = np.empty_like(points)
    _to_body(points, np.ascontiguousarray(R), np.ascontiguousarray(o_mm), out)
    return out


def moving_average(x: FloatArray, window: int) -> FloatArray:
    """Centred, NaN-aware moving average along axis 0 (edges use the part of the window inside).

    Parameters
    ----------
    x : array, shape (n, ...)
        Samples, NaN where missing.
    window : int
        Odd number of samples (1 or less: a copy of ``x``).

    Returns
    -------
    array, shape (n, ...)
        The average of the finite samples in each window; NaN where ``x`` is NaN (gaps stay gaps).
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


def bridge_pose_gaps(R: FloatArray, o_mm: FloatArray, max_gap_frames: int) -> tuple[FloatArray, FloatArray, BoolArray]:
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
    for a, b in zip(starts, stops, strict=True):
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
