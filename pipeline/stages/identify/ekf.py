"""Extended Kalman filter and RTS smoother for joint-angle identification (paper eq. 3).

The model is the paper's random walk

.. math::

    q_k = q_{k-1} + w_k, \\quad w_k \\sim N(0, Q), \\qquad
    y_k = f(q_k) + v_k, \\quad v_k \\sim N(0, \\sigma^2 I),

with ``f`` the marker model (markers in the chest-plate frame, mm) and the
update linearised with the analytic Jacobian ``H_k = df/dq``.

Why a hand-written kernel: the filter runs over ~1.5 million frames, and a
general library filter (or a batched numpy one) spends its time inverting the
48x48 innovation covariance ``S = H P H^T + R``. With an isotropic ``R`` the
update has the equivalent *information form* (a 7x7 problem)

.. math::

    \\Lambda_k = P_{k|k-1}^{-1} + \\sigma^{-2} \\sum_{m\\,\\mathrm{visible}} J_m^T J_m,
    \\qquad \\hat q_{k|k} = \\hat q_{k|k-1} + \\Lambda_k^{-1} \\sigma^{-2}
    \\sum_m J_m^T \\tilde r_m, \\qquad P_{k|k} = \\Lambda_k^{-1},

which is the same gain ``K_k = P H^T S^{-1}`` (matrix inversion lemma) and lets
missing markers simply drop out of the sums (no zero filling). The kernel is
compiled with numba and processes all trials of a batch in one call; the
marker positions and Jacobians ``J_m`` come from the core's kinematics kernel
(:data:`pipeline.core.arm.kernel.EXACT`).

Strict IEEE arithmetic, no ``fastmath``: with numba's fastmath flags (FMA
contraction, reassociation) the filter's output depended, in the last bits,
on whether its code had just been compiled or was loaded from numba's on-disk
cache (LLVM fuses differently across the inlined calls), so a first and a
second run of the same settings differed by ~1e-15 rad. Without them the
output is the same every time, and the filter is no slower.

Robustness, beyond the paper:

* **initial state from several starts** - each trial starts from a bounded
  least-squares fit of its first frames; a fit that is suspect (much worse
  than the subject's other trials, or beaten by another start before any
  iteration) is redone from the subject's best-fitting trials' starts, the
  zero pose and the middle of ``D_q``, keeping the best (:func:`initial_states`);
* **iterated update** - when the update step exceeds ``relin_tol_rad`` (after a
  gap, or at the start) the measurement is re-linearised at the new estimate
  (Gauss-Newton on the MAP cost; the plain EKF is the first iteration);
* **innovation gate** - a marker whose *posterior* residual still exceeds
  ``gate_mm`` after the update is a swap or a ghost: it is removed from that
  frame's update (its contribution subtracted from the sums) and the update is
  redone. Gating the posterior rather than the prior residual accounts for the
  state uncertainty ``P`` for free: after a long gap the prior innovation of
  the returning support is large but the update absorbs it. A support whose
  three or more visible markers all fail the gate is kept: every marker of a
  rigid support jumping at once is far less likely than a state that is off,
  and gating it would lose that segment for good. The gate adapts to the
  noise of the data (:func:`identify_batch`): each trial's gate is
  ``max(gate_mm, gate_sigmas * sigma)`` with ``sigma`` a robust scale of the
  trial's marker residuals after a first pass (:func:`adaptive_gates`), so a
  skin-marker set whose markers sit 10 mm off a rigid model is not gated as
  if every sample were a swap, while 1 mm camera noise keeps ``gate_mm``;
* **joint limits** - every estimate is clamped to ``D_q``;
* **Rauch-Tung-Striebel smoothing** - for a random walk (``F = I``) the
  smoother gain is ``C_k = P_{k|k} P_{k+1|k}^{-1} = I - Q P_{k+1|k}^{-1}``, so
  the backward pass needs only the stored inverse predicted covariances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from pipeline.config.identify import IdentifyConfig
from pipeline.core.arm.kernel import EXACT, workspace
from pipeline.core.markers.chain import MarkerChain, full_support_frames, pose_from_supports, support_counts
from pipeline.core.vocabulary.columns import FLAG_CLAMPED, FLAG_NO_MARKER, FLAG_SUPPORT_MISSING, FLAG_UNCERTAIN
from pipeline.core.vocabulary.types import FloatArray

#: Markers (m, 3) and their Jacobian (m, 3, 7) at one pose: the kernel's strict-IEEE flavour (a
#: module global, so that the compiled loops below can call it).
_markers_at = EXACT.attached_points


@dataclass(frozen=True)
class EkfResult:
    """Identified joint angles of a batch of trials (concatenated frames).

    Attributes
    ----------
    q_rad : array, shape (n_frames, 7)
        Smoothed (or filtered) joint angles, inside the joint limits, never NaN.
    q_filtered_rad : array, shape (n_frames, 7)
        Forward-filter estimates (the paper's filter).
    n_used : array of int, shape (n_frames,)
        Markers used in each frame's update.
    n_gated : array of int, shape (n_frames,)
        Visible markers rejected by the gate.
    innovation_ss_mm2 : array, shape (n_frames,)
        Sum over the used markers of the squared innovation ``|y - f(q_{k|k-1})|^2``.
    flags : array of uint8, shape (n_frames,)
        :data:`FLAG_NO_MARKER` | :data:`FLAG_SUPPORT_MISSING` | :data:`FLAG_CLAMPED` | :data:`FLAG_UNCERTAIN`.
    std_rad : array, shape (n_frames, 7)
        Filtered standard deviation of each joint angle.
    used : array of bool, shape (n_frames, m)
        Which marker samples entered the update.
    gate_mm : array, shape (n_trials,)
        The gate each trial was filtered with (mm).
    """

    q_rad: FloatArray
    q_filtered_rad: FloatArray
    std_rad: FloatArray
    n_used: np.ndarray
    n_gated: np.ndarray
    innovation_ss_mm2: FloatArray
    flags: np.ndarray
    used: np.ndarray
    gate_mm: FloatArray


# ----------------------------------------------------------------------------- compiled kernels


@njit(cache=True)
def _cholesky(A, L, dinv):
    """Lower Cholesky factor of a 7x7 SPD matrix and 1 / its diagonal; False if not SPD.

    Only the lower triangle of ``L`` is written (and read by the solvers).
    """
    for j in range(7):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        dinv[j] = inv
        for i in range(j + 1, 7):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return True


@njit(cache=True)
def _chol_solve(L, dinv, b, x):
    """Solve L L^T x = b (7x7)."""
    for i in range(7):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * dinv[i]
    for i in range(6, -1, -1):
        s = x[i]
        for k in range(i + 1, 7):
            s -= L[k, i] * x[k]
        x[i] = s * dinv[i]


@njit(cache=True)
def _chol_inverse(L, dinv, W, out):
    """out = (L L^T)^-1 = L^-T L^-1 via the triangular inverse W = L^-1 (7x7)."""
    for j in range(7):
        W[j, j] = dinv[j]
        for i in range(j + 1, 7):
            s = 0.0
            for k in range(j, i):
                s += L[i, k] * W[k, j]
            W[i, j] = -s * dinv[i]
    for i in range(7):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, 7):
                s += W[k, i] * W[k, j]
            out[i, j] = s
            out[j, i] = s


@njit(cache=True)
def _accumulate(seg, active, r, J, HtH, Htr):
    """HtH = sum J_m^T J_m, Htr = sum J_m^T r_m over active markers (unscaled).

    Lower triangle first, over the upstream joints only; the three
    coordinates are summed in the innermost expression (faster than a loop).
    """
    for i in range(7):
        Htr[i] = 0.0
        for j in range(7):
            HtH[i, j] = 0.0
    for m in range(seg.shape[0]):
        if not active[m]:
            continue
        nj = 3 + 2 * seg[m]  # only the upstream joints' columns are non-zero
        r0, r1, r2 = r[m, 0], r[m, 1], r[m, 2]
        for i in range(nj):
            j0, j1, j2 = J[m, 0, i], J[m, 1, i], J[m, 2, i]
            Htr[i] += j0 * r0 + j1 * r1 + j2 * r2
            for j in range(i + 1):
                HtH[i, j] += j0 * J[m, 0, j] + j1 * J[m, 1, j] + j2 * J[m, 2, j]
    for i in range(7):
        for j in range(i):
            HtH[j, i] = HtH[i, j]


@njit(cache=True)
def _remove_marker(seg, m, r, J, HtH, Htr):
    """Subtract one marker's contribution from the normal equations."""
    nj = 3 + 2 * seg[m]
    for c in range(3):
        for i in range(nj):
            Htr[i] -= J[m, c, i] * r[m, c]
            for j in range(nj):
                HtH[i, j] -= J[m, c, i] * J[m, c, j]


@njit(cache=True)
def _solve_update(Y, HtH, Htr, x_lin, x_pred, inv_r2, Lam, L, dinv, b, delta):
    """delta of the information-form (Gauss-Newton) update; False if singular."""
    for i in range(7):
        s = inv_r2 * Htr[i]
        for j in range(7):
            Lam[i, j] = Y[i, j] + inv_r2 * HtH[i, j]
            s -= Y[i, j] * (x_lin[j] - x_pred[j])
        b[i] = s
    if not _cholesky(Lam, L, dinv):
        return False
    _chol_solve(L, dinv, b, delta)
    return True


@njit(cache=True)
def _keep_prediction(k, x, Ppred, P, x_f, var_f):
    """Frame ``k`` has no usable update: its estimate and covariance are the prediction's."""
    for i in range(7):
        x_f[k, i] = x[i]
        for j in range(7):
            P[i, j] = Ppred[i, j]
        var_f[k, i] = P[i, i]


@njit(cache=True)
def _filter_batch(y, offsets, x0, p0_var, q_var, inv_r2, gate2, max_iter, relin_tol,
                  seg, local, l_ua, l_fa, t, lo, hi,
                  x_f, Y_p, var_f, n_used, n_gated, innov_ss, flags, used):
    """Forward EKF over every trial of a batch.

    Parameters
    ----------
    y : (N, m, 3) markers (chest frame, mm), NaN where missing
    offsets : (T + 1,) frame offsets of the trials in ``y``
    x0 : (T, 7) initial states; p0_var, q_var : (7,) diagonal of P_0 and Q
    gate2 : (T,) squared gate of each trial (mm^2; inf: no gate)
    Outputs (filled): x_f (N, 7), Y_p (N, 7, 7) = inverse predicted covariances,
    var_f (N, 7) = diagonal of P_{k|k}, n_used, n_gated (N,), innov_ss (N,),
    flags (N,), used (N, m).
    """
    m_count = seg.shape[0]
    work, origins, axes = workspace()
    pos = np.empty((m_count, 3))
    J = np.zeros((m_count, 3, 7))
    r = np.empty((m_count, 3))
    r0 = np.empty(m_count)
    active = np.zeros(m_count, dtype=np.bool_)
    P = np.zeros((7, 7))
    Ppred = np.zeros((7, 7))
    L = np.zeros((7, 7))
    Lam = np.zeros((7, 7))
    HtH = np.zeros((7, 7))
    Htr = np.zeros(7)
    b = np.zeros(7)
    delta = np.zeros(7)
    dinv = np.zeros(7)
    W = np.zeros((7, 7))
    x = np.zeros(7)
    x_lin = np.zeros(7)
    seg_count = np.zeros(3, dtype=np.int64)
    seg_out = np.zeros(3, dtype=np.int64)
    candidate = np.zeros(m_count, dtype=np.bool_)
    for trial in range(offsets.shape[0] - 1):
        a, z = offsets[trial], offsets[trial + 1]
        g2 = gate2[trial]
        for i in range(7):
            x[i] = x0[trial, i]
            for j in range(7):
                P[i, j] = 0.0
            P[i, i] = p0_var[i]
        for k in range(a, z):
            # Prediction: q_{k|k-1} = q_{k-1|k-1}, P_{k|k-1} = P_{k-1|k-1} + Q.
            for i in range(7):
                for j in range(7):
                    Ppred[i, j] = P[i, j]
                if k > a:
                    Ppred[i, i] += q_var[i]
            _cholesky(Ppred, L, dinv)
            _chol_inverse(L, dinv, W, Y_p[k])
            Y = Y_p[k]
            n_act = 0
            for mk in range(m_count):
                ok = np.isfinite(y[k, mk, 0]) and np.isfinite(y[k, mk, 1]) and np.isfinite(y[k, mk, 2])
                active[mk] = ok
                if ok:
                    n_act += 1
            fl = 0
            if n_act == 0:
                # No usable marker: the state is only predicted.
                _keep_prediction(k, x, Ppred, P, x_f, var_f)
                flags[k] = FLAG_NO_MARKER
                n_used[k] = 0
                n_gated[k] = 0
                innov_ss[k] = 0.0
                continue
            for i in range(7):
                x_lin[i] = x[i]
            solved = False
            for it in range(max_iter):
                _markers_at(x_lin, seg, local, l_ua, l_fa, t, work, origins, axes, pos, J, True)
                for mk in range(m_count):
                    if active[mk]:
                        s = 0.0
                        for c in range(3):
                            r[mk, c] = y[k, mk, c] - pos[mk, c]
                            s += r[mk, c] * r[mk, c]
                        if it == 0:
                            r0[mk] = s  # prior innovation
                _accumulate(seg, active, r, J, HtH, Htr)
                solved = _solve_update(Y, HtH, Htr, x_lin, x, inv_r2, Lam, L, dinv, b, delta)
                if not solved:
                    break
                big = 0.0
                for i in range(7):
                    big = max(big, abs(delta[i]))
                if it == max_iter - 1 or big < relin_tol:
                    break
                for i in range(7):
                    x_lin[i] = min(max(x_lin[i] + delta[i], lo[i]), hi[i])
            # Innovation gate on the posterior residual r_m - J_m delta (linearised).
            n_gate = 0
            if solved:
                for g in range(3):
                    seg_count[g] = 0
                    seg_out[g] = 0
                for mk in range(m_count):
                    candidate[mk] = False
                    if not active[mk]:
                        continue
                    nj = 3 + 2 * seg[mk]
                    s = 0.0
                    for c in range(3):
                        ec = r[mk, c]
                        for i in range(nj):
                            ec -= J[mk, c, i] * delta[i]
                        s += ec * ec
                    seg_count[seg[mk]] += 1
                    if s > g2:
                        candidate[mk] = True
                        seg_out[seg[mk]] += 1
                for mk in range(m_count):
                    # A whole support (three or more markers) outside the gate
                    # means the state is off (e.g. after a long gap), not that
                    # every marker jumped at once: keep it and let it pull.
                    g = seg[mk]
                    if candidate[mk] and not (seg_count[g] >= 3 and seg_out[g] == seg_count[g]):
                        active[mk] = False
                        _remove_marker(seg, mk, r, J, HtH, Htr)
                        n_gate += 1
                if n_gate > 0:
                    solved = _solve_update(Y, HtH, Htr, x_lin, x, inv_r2, Lam, L, dinv, b, delta)
            n_act -= n_gate
            if not solved or n_act == 0:
                _keep_prediction(k, x, Ppred, P, x_f, var_f)
                flags[k] = FLAG_NO_MARKER
                n_used[k] = 0
                n_gated[k] = n_gate
                innov_ss[k] = 0.0
                for mk in range(m_count):
                    used[k, mk] = False
                continue
            ss = 0.0
            seg_count[:] = 0
            for mk in range(m_count):
                used[k, mk] = active[mk]
                if active[mk]:
                    ss += r0[mk]
                    seg_count[seg[mk]] += 1
            for g in range(3):
                if seg_count[g] == 0:
                    fl |= FLAG_SUPPORT_MISSING
            for i in range(7):
                v = x_lin[i] + delta[i]
                if v < lo[i]:
                    v = lo[i]
                    fl |= FLAG_CLAMPED
                elif v > hi[i]:
                    v = hi[i]
                    fl |= FLAG_CLAMPED
                x[i] = v
                x_f[k, i] = v
            # P_{k|k} = Lambda^-1 (Lam was overwritten by the factor only in L).
            _chol_inverse(L, dinv, W, P)
            for i in range(7):
                var_f[k, i] = P[i, i]
            flags[k] = fl
            n_used[k] = n_act
            n_gated[k] = n_gate
            innov_ss[k] = ss


@njit(cache=True)
def _rts_batch(x_f, Y_p, offsets, q_var, lo, hi, x_s, flags):
    """Backward RTS pass: x_s[k] = x_s[k+1] - Q P_{k+1|k}^{-1} (x_s[k+1] - x_f[k])."""
    d = np.zeros(7)
    for trial in range(offsets.shape[0] - 1):
        a, z = offsets[trial], offsets[trial + 1]
        for i in range(7):
            x_s[z - 1, i] = x_f[z - 1, i]
        for k in range(z - 2, a - 1, -1):
            for i in range(7):
                d[i] = x_s[k + 1, i] - x_f[k, i]
            for i in range(7):
                s = 0.0
                for j in range(7):
                    s += Y_p[k + 1, i, j] * d[j]
                v = x_s[k + 1, i] - q_var[i] * s
                if v < lo[i]:
                    v = lo[i]
                    flags[k] |= FLAG_CLAMPED
                elif v > hi[i]:
                    v = hi[i]
                    flags[k] |= FLAG_CLAMPED
                x_s[k, i] = v


@njit(cache=True)
def _fit_pose(y, frames, q0, seg, local, l_ua, l_fa, t, lo, hi, n_iter, q_out):
    """Bounded Levenberg-Marquardt fit of one static pose to several frames.

    Parameters: y (N, m, 3) markers; frames (F,) frame indices; q0 (7,) start.
    Missing markers drop out. Returns the final RMS marker distance (mm).
    """
    m_count = seg.shape[0]
    work, origins, axes = workspace()
    pos = np.empty((m_count, 3))
    J = np.zeros((m_count, 3, 7))
    r = np.empty((m_count, 3))
    active = np.zeros(m_count, dtype=np.bool_)
    A = np.zeros((7, 7))
    g = np.zeros(7)
    HtH = np.zeros((7, 7))
    Htr = np.zeros(7)
    L = np.zeros((7, 7))
    dinv = np.zeros(7)
    delta = np.zeros(7)
    q = np.empty(7)
    q_try = np.empty(7)
    for i in range(7):
        q[i] = min(max(q0[i], lo[i]), hi[i])
    lam = 1e-3
    cost = np.inf
    count = 0
    for it in range(n_iter + 1):
        # cost, gradient and Gauss-Newton matrix at q
        c_new = 0.0
        count = 0
        for i in range(7):
            g[i] = 0.0
            for j in range(7):
                A[i, j] = 0.0
        _markers_at(q, seg, local, l_ua, l_fa, t, work, origins, axes, pos, J, True)
        for f in range(frames.shape[0]):
            k = frames[f]
            for mk in range(m_count):
                ok = np.isfinite(y[k, mk, 0]) and np.isfinite(y[k, mk, 1]) and np.isfinite(y[k, mk, 2])
                active[mk] = ok
                if ok:
                    count += 1
                    for c in range(3):
                        r[mk, c] = y[k, mk, c] - pos[mk, c]
                        c_new += r[mk, c] * r[mk, c]
            _accumulate(seg, active, r, J, HtH, Htr)
            for i in range(7):
                g[i] += Htr[i]
                for j in range(7):
                    A[i, j] += HtH[i, j]
        if it > 0 and c_new > cost:
            # rejected step: go back and damp more
            for i in range(7):
                q[i] = q_try[i]
            lam *= 10.0
            if lam > 1e8:
                break
            continue
        cost = c_new
        for i in range(7):
            q_try[i] = q[i]  # last accepted point
        # damped normal equations (A + lam diag(A) + eps I) delta = g
        for i in range(7):
            A[i, i] += lam * A[i, i] + 1e-9
        if not _cholesky(A, L, dinv):
            break
        _chol_solve(L, dinv, g, delta)
        step = 0.0
        for i in range(7):
            v = min(max(q[i] + delta[i], lo[i]), hi[i])
            step = max(step, abs(v - q[i]))
            q[i] = v
        lam = max(lam * 0.3, 1e-9)
        if step < 1e-7:
            break
    # q_try holds the best point seen
    for i in range(7):
        q_out[i] = q_try[i]
    return np.sqrt(cost / max(count, 1))


@njit(cache=True)
def _marker_residuals(q, y, seg, local, l_ua, l_fa, t, out):
    """out[k, m] = |y_km - f_m(q_k)|^2 (mm^2) for every marker sample; NaN where it is missing."""
    n, m_count = out.shape
    work, origins, axes = workspace()
    pos = np.empty((m_count, 3))
    J = np.zeros((m_count, 3, 7))
    for k in range(n):
        _markers_at(q[k], seg, local, l_ua, l_fa, t, work, origins, axes, pos, J, False)
        for mk in range(m_count):
            s = 0.0
            for c in range(3):
                d = y[k, mk, c] - pos[mk, c]
                s += d * d
            out[k, mk] = s  # NaN propagates from a missing sample


# ----------------------------------------------------------------------------- numpy front end

#: Median length of a 3-D vector of independent standard normal coordinates (the chi distribution
#: with 3 degrees of freedom, ``scipy.stats.chi(3).median()``): a marker with isotropic noise of std
#: sigma per coordinate lies a median ``CHI3_MEDIAN * sigma`` from its true position.
CHI3_MEDIAN = 1.5381722544550522
#: Other trials of the batch whose initial fits are tried as starts (those with the lowest RMS).
N_TRIAL_STARTS = 3


def _fit(y, frames, q0, chain, lo, hi, n_iter, q_out):
    """RMS (mm) of the bounded LM fit of one pose to ``frames`` from ``q0`` (``n_iter=0``: of ``q0`` itself)."""
    return _fit_pose(y, frames, q0, chain.segment, chain.local_mm, chain.l_ua_mm, chain.l_fa_mm, chain.shoulder_mm,
                     lo, hi, n_iter, q_out)


def _outliers(d2: FloatArray, segment: np.ndarray, limit_mm: float) -> np.ndarray:
    """Samples beyond ``limit_mm``, shape (F, m) bool, from squared distances ``d2`` (F, m) mm^2.

    A support's samples in a frame are kept (not outliers) when they are every
    visible marker (3 or more) of that support: the same rule as the filter's
    gate, since every marker of a rigid support off at once means the pose is
    off, not that they all jumped.
    """
    out = d2 > limit_mm**2  # NaN (missing) compares False
    visible = np.isfinite(d2)
    for g in range(3):
        cols = segment == g
        n_vis, n_out = visible[:, cols].sum(axis=1), out[:, cols].sum(axis=1)
        keep = (n_vis >= 3) & (n_out == n_vis)
        out[np.ix_(keep, cols)] = False
    return out


def _robust_refit(y: FloatArray, q: FloatArray, chain: MarkerChain, lo: FloatArray, hi: FloatArray,
                  floor_mm: float, n_sigma: float) -> tuple[FloatArray, float]:
    """Refit ``q`` (7,) rad, in place, without the swapped or ghost samples of ``y`` (F, m, 3) mm.

    Returns ``y`` with those samples NaN, and the RMS marker distance (mm) of the refit.

    Nothing happens unless a sample lies beyond ``floor_mm`` of the fit at ``q``.
    Then a fit with a robust loss (scipy ``least_squares``, ``soft_l1`` with the
    scale ``sigma`` of the residuals at ``q``, bounded by ``D_q``) finds the pose
    the majority of the markers agree on, even where a ghost has pulled every
    residual of the plain fit past the floor; the samples beyond the gate of
    that fit (``max(floor_mm, n_sigma * sigma)``, :func:`adaptive_gates`) are
    left out (a support whose every visible marker is out is kept, as in the
    filter's gate) and the plain fit is redone on the rest.
    """
    F = len(y)
    index = np.arange(F, dtype=np.int64)
    d2 = marker_residuals_mm2(np.repeat(q[None], F, axis=0), y, chain)
    visible = np.isfinite(d2)
    if not np.any(d2[visible] > floor_mm**2):
        return y, float(np.sqrt(np.mean(d2[visible])))
    # The loss's scale is the floor's sigma, not the residuals' (a fit pulled by many ghosts inflates
    # them all, and a scale taken from them would make the loss quadratic again).
    scale = floor_mm / max(n_sigma, 1.0)
    mask = np.repeat(visible[..., None], 3, axis=2)

    def residuals(x: FloatArray) -> FloatArray:
        return (chain.predict(np.repeat(x[None], F, axis=0))[0] - y)[mask]

    def jacobian(x: FloatArray) -> FloatArray:
        return chain.predict(np.repeat(x[None], F, axis=0))[1][mask]

    inside = np.clip(q, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    fit = least_squares(residuals, inside, jac=jacobian, bounds=(lo, hi), loss="soft_l1", f_scale=scale, max_nfev=50)
    d2 = marker_residuals_mm2(np.repeat(fit.x[None], F, axis=0), y, chain)
    sigma = float(np.sqrt(np.median(d2[visible]))) / CHI3_MEDIAN
    out = _outliers(d2, chain.segment, max(floor_mm, n_sigma * sigma))
    kept = np.where(out[..., None], np.nan, y)
    rms = _fit(kept, index, fit.x, chain, lo, hi, 30, q)
    return kept, rms


def initial_states(
    markers_mm: FloatArray, offsets: np.ndarray, chain: MarkerChain, limits_rad: tuple[FloatArray, FloatArray],
    n_frames: int, *, restart_ratio: float | None = None, trim_mm: float | None = None, trim_sigmas: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Per-trial initial state: a robust bounded least-squares fit of the first frames, from several starts.

    The first ``n_frames`` frames where every support is seen (or, failing
    that, the first frames with any marker) are fitted with one static pose
    (compiled Levenberg-Marquardt), first from the closed-form support
    estimate of the first of them. Two things can put that fit in the wrong
    basin, and the filter would then follow the wrong branch for the whole
    trial:

    * a swapped or ghost marker in those frames pulls the fit away from the
      pose the other markers agree on. With ``trim_mm``, the
      fit is redone with a robust loss and without the samples beyond the
      trial's gate (:func:`_robust_refit`, only where a sample lies beyond
      ``trim_mm``; a trial without keeps its first fit);
    * the local fit ends in another minimum. With ``restart_ratio``, a trial
      whose fit RMS exceeds ``restart_ratio`` times the median RMS of the
      batch's (one subject's) fits, or which one of the further starts fits
      better before any iteration, is fitted again from those starts: the fits
      of the :data:`N_TRIAL_STARTS` trials of the batch with the lowest RMS
      (repetitions of daily-living tasks start from similar rest postures),
      the zero pose and the middle of ``D_q``. The fit of lowest RMS is kept;
      the first fit is replaced only by one better by more than 1 % (two
      starts that reach the same minimum differ in the last digits, and a
      trial that was right keeps its start).

    Deterministic: the starts, their order and the trimmed samples follow from
    the data.

    Parameters
    ----------
    markers_mm : array, shape (n_frames, m, 3)
    offsets : array of int, shape (n_trials + 1,)
    chain : MarkerChain
    limits_rad : (lower, upper), arrays of shape (7,)
        ``D_q``.
    n_frames : int
        Frames fitted (``identify.initial_frames``).
    restart_ratio : float, optional
        ``identify.restart_ratio``; None: the closed-form start only.
    trim_mm, trim_sigmas : float
        The gate's floor and width (``identify.gate_mm``, ``identify.gate_sigmas``); ``trim_mm`` None: no trimming.

    Returns
    -------
    x0 : array, shape (n_trials, 7)
    fit_rms_mm : array, shape (n_trials,)
        RMS marker distance of the kept fit over the samples it kept (NaN if
        the trial has no marker at all).
    """
    n_trials = len(offsets) - 1
    x0 = np.empty((n_trials, 7))
    rms = np.full(n_trials, np.nan)
    counts = support_counts(markers_mm, chain)
    full = full_support_frames(markers_mm, chain)
    anyv = counts.sum(axis=1) > 0
    lo, hi = limits_rad
    chosen = []
    for i in range(n_trials):
        a, z = offsets[i], offsets[i + 1]
        frames = a + np.flatnonzero(full[a:z])[:n_frames]
        if len(frames) == 0:
            frames = a + np.flatnonzero(anyv[a:z])[:n_frames]
        chosen.append(frames.astype(np.int64))
    firsts = np.array([f[0] if len(f) else 0 for f in chosen], dtype=np.int64)
    # One vectorised closed-form guess for all trials, then a compiled refinement each.
    guesses = pose_from_supports(markers_mm[firsts], chain, lo, hi) if n_trials else np.empty((0, 7))
    fitted_y: list[FloatArray | None] = []  # each trial's fitted frames, outliers NaN
    for i, frames in enumerate(chosen):
        if len(frames) == 0:
            x0[i] = np.clip(np.zeros(7), lo, hi)
            fitted_y.append(None)
            continue
        y = np.ascontiguousarray(markers_mm[frames], dtype=float)
        index = np.arange(len(frames), dtype=np.int64)
        rms[i] = _fit(y, index, guesses[i], chain, lo, hi, 30, x0[i])
        if trim_mm is not None:
            y, rms[i] = _robust_refit(y, x0[i], chain, lo, hi, float(trim_mm), float(trim_sigmas))
        fitted_y.append(y)
    fitted = np.flatnonzero(np.isfinite(rms))
    if restart_ratio is None or fitted.size == 0:
        return x0, rms
    typical = float(np.median(rms[fitted]))
    best = fitted[np.argsort(rms[fitted], kind="stable")[:N_TRIAL_STARTS]]
    generic = np.clip(np.stack([np.zeros(7), 0.5 * (lo + hi)]), lo, hi)
    first_fits = x0.copy()
    q_try = np.empty(7)
    for i in fitted.tolist():
        starts = [first_fits[j] for j in best if j != i] + list(generic)
        y_fit = fitted_y[i]
        assert y_fit is not None  # a trial with a finite fit RMS had frames to fit
        index = np.arange(len(y_fit), dtype=np.int64)
        before = min(_fit(y_fit, index, q, chain, lo, hi, 0, q_try) for q in starts)
        if not (rms[i] > restart_ratio * typical or before < rms[i]):
            continue
        for q in starts:
            r = _fit(y_fit, index, q, chain, lo, hi, 30, q_try)
            if r < 0.99 * rms[i]:
                rms[i] = r
                x0[i] = q_try
    return x0, rms


def run_ekf(
    markers_mm: FloatArray, offsets: np.ndarray, chain: MarkerChain, settings: IdentifyConfig,
    limits_rad: tuple[FloatArray, FloatArray], x0: FloatArray, gate_mm: FloatArray | None = None,
) -> EkfResult:
    """Filter (and smooth) a batch of trials in one compiled pass.

    Parameters
    ----------
    markers_mm : array, shape (n_frames, m, 3)
        Chest-frame markers of the trials, concatenated; NaN where missing.
    offsets : array of int, shape (n_trials + 1,)
        Start of each trial in ``markers_mm`` (and its end, last entry).
    chain : MarkerChain
        The subject's calibrated model.
    settings : IdentifyConfig
        Noise model (``process_std_rad`` per frame, ``measurement_std_mm``, ``initial_std_rad``), gate,
        linearisations, smoother and the ``uncertain_std_rad`` flag threshold.
    limits_rad : (lower, upper), arrays of shape (7,)
        ``D_q``; every estimate is clamped to it.
    x0 : array, shape (n_trials, 7)
        Initial states (see :func:`initial_states`).
    gate_mm : array, shape (n_trials,), optional
        Each trial's gate (see :func:`adaptive_gates`); default ``settings.gate_mm`` for all.
    """
    y = np.ascontiguousarray(markers_mm, dtype=float)
    n, m = y.shape[:2]
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    q_var = np.ascontiguousarray(np.broadcast_to(np.asarray(settings.process_std_rad, float) ** 2, (7,)))
    p0_var = np.full(7, settings.initial_std_rad**2)
    lo = np.ascontiguousarray(limits_rad[0], dtype=float)
    hi = np.ascontiguousarray(limits_rad[1], dtype=float)
    x_f = np.empty((n, 7))
    Y_p = np.empty((n, 7, 7))
    var_f = np.empty((n, 7))
    n_used = np.zeros(n, dtype=np.int16)
    n_gated = np.zeros(n, dtype=np.int16)
    innov = np.zeros(n)
    flags = np.zeros(n, dtype=np.uint8)
    used = np.zeros((n, m), dtype=np.bool_)
    n_trials = len(offsets) - 1
    gates = np.full(n_trials, float(settings.gate_mm)) if gate_mm is None else np.array(gate_mm, dtype=float)
    if gates.shape != (n_trials,):
        raise ValueError(f"gate_mm has shape {gates.shape}, not one gate per trial ({n_trials},)")
    gate2 = np.where(np.isfinite(gates), gates, np.inf) ** 2
    _filter_batch(y, offsets, np.ascontiguousarray(x0, dtype=float), p0_var, q_var,
                  1.0 / settings.measurement_std_mm**2, gate2, int(settings.max_iterations),
                  float(settings.relin_tol_rad), chain.segment, chain.local_mm, chain.l_ua_mm, chain.l_fa_mm,
                  chain.shoulder_mm, lo, hi, x_f, Y_p, var_f, n_used, n_gated, innov, flags, used)
    # Poorly determined frames: a joint's filtered standard deviation beyond the
    # threshold (a support missing for a while, no marker, or a singular pose
    # such as q2 = +-90 deg where q1 and q3 turn about the same axis).
    flags |= np.where(np.sqrt(var_f.max(axis=1)) > settings.uncertain_std_rad, FLAG_UNCERTAIN, 0).astype(np.uint8)
    if settings.smoother:
        x_s = np.empty_like(x_f)
        _rts_batch(x_f, Y_p, offsets, q_var, lo, hi, x_s, flags)
    else:
        x_s = x_f
    return EkfResult(q_rad=x_s, q_filtered_rad=x_f, std_rad=np.sqrt(var_f), n_used=n_used, n_gated=n_gated,
                     innovation_ss_mm2=innov, flags=flags, used=used, gate_mm=gates)


def marker_residuals_mm2(q_rad: FloatArray, markers_mm: FloatArray, chain: MarkerChain) -> FloatArray:
    """Squared distance (mm^2) of every marker sample from the model at ``q_rad``, shape (n, m); NaN where missing."""
    out = np.empty(markers_mm.shape[:2])
    _marker_residuals(np.ascontiguousarray(q_rad, dtype=float), np.ascontiguousarray(markers_mm, dtype=float),
                      chain.segment, chain.local_mm, chain.l_ua_mm, chain.l_fa_mm, chain.shoulder_mm, out)
    return out


def adaptive_gates(residuals_mm2: FloatArray, offsets: np.ndarray, floor_mm: float, n_sigma: float) -> FloatArray:
    """Each trial's gate from the marker noise it shows: ``max(floor_mm, n_sigma * sigma)``.

    ``sigma`` is a robust per-coordinate scale of the trial's marker
    residuals: the median residual distance over every visible sample of the
    trial divided by :data:`CHI3_MEDIAN` (for isotropic normal noise of std
    ``sigma`` per coordinate, exactly ``sigma``). The median, not the mean: a
    minority of swapped or ghost samples (what the gate is for) does not move
    it. The distance itself, not its spread about each marker's own median: a
    skin marker sitting a steady 20 mm off its cluster's rigid layout is model
    error the gate must let through, not a jump. Pooled over the trial's
    markers: one marker wrong for the whole trial stays outside the gate.
    With camera noise of ~1 mm the gate stays at ``floor_mm``.

    Parameters
    ----------
    residuals_mm2 : array, shape (n_frames, m)
        Squared residual distances (:func:`marker_residuals_mm2`), NaN where missing.
    offsets : array of int, shape (n_trials + 1,)
    floor_mm : float
        ``identify.gate_mm``.
    n_sigma : float
        ``identify.gate_sigmas``.

    Returns
    -------
    array, shape (n_trials,)
        Gates (mm); ``floor_mm`` for a trial without any visible sample.
    """
    gates = np.full(len(offsets) - 1, float(floor_mm))
    for i, (a, z) in enumerate(zip(offsets[:-1], offsets[1:], strict=True)):
        d2 = residuals_mm2[a:z]
        d2 = d2[np.isfinite(d2)]
        if d2.size:
            gates[i] = max(float(floor_mm), n_sigma * float(np.sqrt(np.median(d2))) / CHI3_MEDIAN)
    return gates


def identify_batch(
    markers_mm: FloatArray, offsets: np.ndarray, chain: MarkerChain, settings: IdentifyConfig,
    limits_rad: tuple[FloatArray, FloatArray], x0: FloatArray,
) -> tuple[EkfResult, FloatArray]:
    """The filter with each trial's gate adapted to the marker noise it shows (a second pass where it differs).

    The first pass gates at ``settings.gate_mm``; the residuals of its
    (smoothed) angles give each trial's gate (:func:`adaptive_gates` with
    ``settings.gate_sigmas``; 0 keeps the fixed gate). Only the trials whose
    gate rises above ``gate_mm`` are filtered again, so data with
    camera-level noise costs one pass and gets the fixed gate's result.

    Returns
    -------
    result : EkfResult
        Of each trial's last pass (``result.gate_mm``: the gate it used).
    residuals_mm2 : array, shape (n_frames, m)
        Squared marker residuals at ``result.q_rad`` (NaN where missing).
    """
    res = run_ekf(markers_mm, offsets, chain, settings, limits_rad, x0)
    d2 = marker_residuals_mm2(res.q_rad, markers_mm, chain)
    if not settings.gate_sigmas > 0:
        return res, d2
    gates = adaptive_gates(d2, offsets, settings.gate_mm, settings.gate_sigmas)
    redo = np.flatnonzero(gates > res.gate_mm)
    if redo.size == 0:
        return res, d2
    frames = np.concatenate([np.arange(offsets[i], offsets[i + 1]) for i in redo])
    sub_offsets = np.concatenate([[0], np.cumsum(np.diff(offsets)[redo])])
    again = run_ekf(markers_mm[frames], sub_offsets, chain, settings, limits_rad, x0[redo], gate_mm=gates[redo])
    for name in ("q_rad", "q_filtered_rad", "std_rad", "n_used", "n_gated", "innovation_ss_mm2", "flags", "used"):
        getattr(res, name)[frames] = getattr(again, name)
    res.gate_mm[redo] = again.gate_mm
    d2[frames] = marker_residuals_mm2(again.q_rad, markers_mm[frames], chain)
    return res, d2
