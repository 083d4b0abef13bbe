"""Time normalisation of joint trajectories onto a common grid (paper eq. 4).

The paper says it uses "Dynamic Time Warping", but its eq. 4 is an affine
warp: for each trial ``i`` it seeks the time stretch :math:`S_i > 0` and shift
:math:`T_i` (s) that solve

.. math::
    (S_i, T_i) = \\arg\\min_{S_i > 0,\\, T_i} \\lVert q_{ref}(t) - q_i(S_i t - T_i) \\rVert ,
    \\qquad t \\in [0, t_{ref}],

against a reference trajectory :math:`q_{ref}` of duration :math:`t_{ref}`.
The warped trial :math:`q_i(S_i t - T_i)` then lives on the reference's time
base and is resampled at ``n_samples`` points of normalised time
``t_norm = t / t_ref`` in [0, 1]. This module implements eq. 4 (the default,
:func:`fit_affine_warps`, one batched fit over every trial of the dataset,
each against its group's reference), and two alternatives: full
multivariate DTW (:func:`dtw_normalize`, dtaidistance) and scikit-fda's
Fisher-Rao elastic registration (:func:`elastic_normalize`).

Conventions
-----------
* A trial's time starts at 0 at its first sample (``time_s - time_s[0]``) and
  is resampled onto a uniform grid if it is not uniform already.
* Outside its recorded span a trial is held at its first/last sample (the arm
  is at rest there), so a warp whose window pokes out of the trial reads the
  end posture; how much of the window does is reported
  (``extrapolated_fraction``), and too much makes eq. 4's fit unusable, as
  does a window covering too little of the trial (``coverage``) or a stretch
  stuck on its ``max_stretch_ratio`` bound (no interior minimum); see below
  for what such a trial gets.
* The norm of eq. 4 is the L2 norm over the reference window and the seven
  joints (rad), discretised on ``n_fit`` equally spaced reference times.
* Where the fit starts (``normalize.initial_warp``): by default at the warp
  that maps the reference's *movement span* onto the trial's
  (:func:`movement_spans`: where the cumulative squared joint speed passes
  2 % and 98 % of its total), so both movements are first brought to a
  common length and the least squares estimates only the residual warp;
  ``S`` is bounded to ``max_stretch_ratio`` around that start. Recorded
  trials rest for as long as the operator let the recording run, and the
  same task's movements can differ in speed by a factor of two, so the
  ratio of the recordings' durations (``initial_warp=duration``, the
  earlier method) can start, and bound, the fit far from the right stretch.
* When eq. 4 has no usable minimum (the stretch ends on its bound, or the
  window falls too far outside the trial or covers too little of it) the
  trial keeps the movement span warp (:func:`_accepted_warps`). On recorded
  data this happens when two participants move the same task with
  different joint proportions: eq. 4's cost is then nearly flat in ``S``
  and only falls as the window shrinks, so its "minimum" sits on whichever
  bound is nearer. The fallback is still a warp
  of eq. 4's family ``t -> S t - T``, chosen by the one timing cue left (the
  movement's start and end) instead of by a cost that does not determine
  it; a nonlinear fallback (DTW) would change the family and, with
  mismatched shapes, align them on their differences.
* A trial is rejected as ``shape_mismatch`` when, after its warp, eq. 4's
  residual is larger than ``max_shape_residual`` (1) times its reference's
  RMS excursion about its mean: it matches the reference no better than a
  constant posture would (half a trial, another task). This, not a stretch
  bound, is the test of "does this trial have the task's shape".
* By default (``normalize.remove_offset``) the comparison allows each trial
  a constant offset per joint, eliminated in closed form: eq. 4 read
  literally compares raw angles, so a subject whose mean posture differs from
  the reference's (the dominant between-subject difference) gets its warp
  pulled towards stretching into the rest phases, where the end postures
  cancel part of the offset. Timing is what eq. 4 is meant to align; the
  offset is not removed from the output curves. ``remove_offset=false`` gives
  the literal eq. 4.

How the reference is chosen (:func:`choose_reference`): within a group
(one task, or the whole dataset), among the trials that are long enough and
not flat, the one whose duration is the median of the group (ties: the
lowest ``(subject, task, rep)``). It is a real, typical recording, and its
choice depends on no random state. Optionally the reference is then replaced
by the mean of the aligned trials and the alignment repeated
(``reference_iterations``), a Procrustes-style refinement that makes the
result less dependent on the one trial picked.

One reference for the whole dataset (``normalize.reference=global``) is
offered because the paper speaks of "a reference signal", but eq. 4 cannot
map one task's motion onto another's: on the default synthetic dataset that
option rejects more than half of the trials (warp out of range), so the
default is one reference per task.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.config.normalize import InitialWarp, Method, NormalizeConfig, Reference
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.normalize.joint_trials import JointTrial, Rejected, trial_label


@dataclass(frozen=True)
class PaddedTrials:
    """Trials of different lengths stored end to end (vectorised evaluation).

    Attributes
    ----------
    values : array, shape (total_frames, 7)
        Every trial's joint angles (rad), one trial after the other.
    derivative : array, shape (total_frames, 7)
        Their central-difference time derivative (rad/s; one-sided at each
        trial's first and last frame).
    offsets : array of int, shape (n_trials,)
        Row of each trial's first frame.
    n_frames : array of int, shape (n_trials,)
    dt_s : array, shape (n_trials,)
        Sample period of each trial (s).
    """

    values: FloatArray
    derivative: FloatArray
    offsets: np.ndarray
    n_frames: np.ndarray
    dt_s: FloatArray

    @property
    def duration_s(self) -> FloatArray:
        """Recorded span of each trial, ``(n_frames - 1) * dt`` (s)."""
        return (self.n_frames - 1) * self.dt_s

    @classmethod
    def from_list(cls, curves: list[FloatArray], dt_s: FloatArray) -> PaddedTrials:
        """Store uniformly sampled trials, each of shape (n_frames_i, 7), n_frames_i >= 2."""
        n_frames = np.array([c.shape[0] for c in curves], dtype=np.int64)
        if np.any(n_frames < 2):
            raise ValueError("every trial needs at least 2 frames")
        dt_s = np.asarray(dt_s, dtype=float)
        values = np.concatenate(curves, axis=0)
        offsets = np.concatenate([[0], np.cumsum(n_frames)[:-1]]).astype(np.int64)
        # Central differences over the concatenation (in place: these arrays
        # are large), then one-sided ones at each trial's first and last
        # frame, where the neighbour belongs to another trial.
        deriv = np.empty_like(values)
        np.subtract(values[2:], values[:-2], out=deriv[1:-1])
        deriv[1:-1] /= (2.0 * np.repeat(dt_s, n_frames))[1:-1, None]
        first, last = offsets, offsets + n_frames - 1
        deriv[first] = (values[first + 1] - values[first]) / dt_s[:, None]
        deriv[last] = (values[last] - values[last - 1]) / dt_s[:, None]
        return cls(values=values, derivative=deriv, offsets=offsets, n_frames=n_frames, dt_s=dt_s)

    def evaluate(
        self, s: FloatArray, *, with_derivative: bool = False, rows: np.ndarray | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """Linear interpolation of every trial at its own times.

        Parameters
        ----------
        s : array, shape (n_trials, m)
            Times (s) in each trial's own time base.
        rows : array of int, optional
            Evaluate only these trials (``s`` then has one row per entry).

        Returns
        -------
        q : array, shape (n_trials, m, 7)
            Joint angles (rad), held at the end samples outside the trial.
        dq : array, shape (n_trials, m, 7) or None
            Time derivative (rad/s), zero outside the trial (the hold).
        """
        dt, n_frames, offsets = (
            (self.dt_s, self.n_frames, self.offsets) if rows is None
            else (self.dt_s[rows], self.n_frames[rows], self.offsets[rows])
        )
        pos = s / dt[:, None]
        last = (n_frames - 1)[:, None].astype(float)
        inside = (pos >= 0.0) & (pos <= last)
        pos = np.clip(pos, 0.0, last)
        i0 = np.minimum(pos.astype(np.int64), (n_frames - 2)[:, None])  # pos >= 0: floor
        frac = (pos - i0)[..., None]
        # One flat gather per end point (much faster than take_along_axis).
        flat = (i0 + offsets[:, None]).ravel()
        v0 = np.take(self.values, flat, axis=0).reshape(*s.shape, N_JOINTS)
        v1 = np.take(self.values, flat + 1, axis=0).reshape(*s.shape, N_JOINTS)
        q = v0 + frac * (v1 - v0)
        if not with_derivative:
            return q, None
        d0 = np.take(self.derivative, flat, axis=0).reshape(*s.shape, N_JOINTS)
        d1 = np.take(self.derivative, flat + 1, axis=0).reshape(*s.shape, N_JOINTS)
        return q, (d0 + frac * (d1 - d0)) * inside[..., None]


@dataclass(frozen=True)
class AffineWarps:
    """Result of eq. 4 for a group of trials.

    Attributes
    ----------
    stretch : array, shape (n_trials,)
        :math:`S_i` (dimensionless, > 0): trial seconds per reference second.
    shift_s : array, shape (n_trials,)
        :math:`T_i` (s): the trial time at reference time ``t`` is ``S_i t - T_i``.
    rms_rad : array, shape (n_trials,)
        RMS residual of eq. 4 over the window and the joints (rad).
    extrapolated_fraction : array, shape (n_trials,)
        Fraction of the reference window mapped outside the trial's span.
    coverage : array, shape (n_trials,)
        Fraction of the trial's own span that the window covers.
    at_bound : array of bool, shape (n_trials,)
        ``S`` ended on its ``max_stretch_ratio`` limit: no interior minimum.
    initial_stretch, initial_shift_s : array, shape (n_trials,)
        The warp the fit started from and bounded ``S`` around (the movement
        span map, or the duration ratio with the windows' centres matched).
    initial_rms_rad, initial_extrapolated_fraction, initial_coverage : array, shape (n_trials,)
        The same measures at the initial warp.
    initial_from_movement : array of bool, shape (n_trials,)
        The initial warp maps the reference's movement span onto the trial's
        (False: the duration ratio, by choice or because a span was empty).
    reference_spread_rad : array, shape (n_trials,)
        RMS of the trial's reference about its per-joint mean over the window
        (rad): the scale of eq. 4's residual for a trial that shares none of
        the reference's shape.
    """

    stretch: FloatArray
    shift_s: FloatArray
    rms_rad: FloatArray
    extrapolated_fraction: FloatArray
    coverage: FloatArray
    at_bound: np.ndarray
    initial_stretch: FloatArray
    initial_shift_s: FloatArray
    initial_rms_rad: FloatArray
    initial_extrapolated_fraction: FloatArray
    initial_coverage: FloatArray
    initial_from_movement: np.ndarray
    reference_spread_rad: FloatArray

    @property
    def shape_residual(self) -> FloatArray:
        """``rms_rad / reference_spread_rad``: 0 a perfect match, 1 no better than a constant posture."""
        return self.rms_rad / np.maximum(self.reference_spread_rad, 1e-12)


class FlatReferenceError(ValueError):
    """The reference trajectory does not move: eq. 4 has no unique solution."""


def check_reference(reference: FloatArray, ref_dt_s: float, flat_tol_rad: float) -> None:
    """Refuse a reference that is too short, non-finite or flat (raises ValueError)."""
    if reference.ndim != 2 or reference.shape[1] != N_JOINTS or reference.shape[0] < 3:
        raise ValueError(f"reference must have shape (n_frames >= 3, 7), got {reference.shape}")
    if not np.all(np.isfinite(reference)):
        raise ValueError("reference has non-finite samples")
    if not ref_dt_s > 0:
        raise ValueError(f"reference sample period must be > 0, got {ref_dt_s}")
    span = np.ptp(reference, axis=0)
    if np.all(span < flat_tol_rad):
        raise FlatReferenceError(
            f"flat reference: no joint moves more than {span.max():.2e} rad (< {flat_tol_rad} rad), "
            "so eq. 4 cannot determine a stretch and shift"
        )


def warp_window_stats(
    stretch: FloatArray, shift_s: FloatArray, ref_duration_s: float, trial_duration_s: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Extrapolated fraction of the window and coverage of the trial.

    The window ``[-T, S t_ref - T]`` (trial time) is compared with the trial's
    span ``[0, d]``.
    """
    lo = -shift_s
    hi = stretch * ref_duration_s - shift_s
    overlap = np.clip(np.minimum(hi, trial_duration_s) - np.maximum(lo, 0.0), 0.0, None)
    window = hi - lo
    return 1.0 - overlap / window, overlap / trial_duration_s


#: Half-width (s) of the central difference that gives the joint speed of :func:`movement_spans`.
SPEED_HALF_WINDOW_S = 0.05


def joint_speed_squared(trials: PaddedTrials, half_window_s: float = SPEED_HALF_WINDOW_S) -> FloatArray:
    """``|dq/dt|^2`` (rad^2/s^2) of every frame, shape (total_frames,), from a central difference over
    ``+-half_window_s`` (shortened at each trial's ends).

    A sample-to-sample difference turns white angle noise ``sigma`` into a
    speed noise of ``sigma / dt``; over ``+-h`` frames it is ``h`` times smaller,
    and its square, which :func:`movement_spans` sums over the rest phases,
    ``h^2`` times (25 at 100 Hz).
    """
    n_total = trials.values.shape[0]
    trial_of = np.repeat(np.arange(trials.n_frames.size), trials.n_frames)
    first = trials.offsets[trial_of]
    last = first + trials.n_frames[trial_of] - 1
    h = np.maximum(np.rint(half_window_s / trials.dt_s), 1).astype(np.int64)[trial_of]
    k = np.arange(n_total)
    hi, lo = np.minimum(k + h, last), np.maximum(k - h, first)
    dq = (trials.values[hi] - trials.values[lo]) / ((hi - lo) * trials.dt_s[trial_of])[:, None]
    return np.einsum("ij,ij->i", dq, dq)


def movement_spans(trials: PaddedTrials, quantile: float) -> tuple[FloatArray, FloatArray]:
    """Start and end (s) of each trial's movement, from its joint speed.

    The movement span is where the cumulative squared joint speed
    :math:`E(t) = \\int_0^t \\lVert \\dot q \\rVert^2` (:func:`joint_speed_squared`)
    passes ``quantile`` and ``1 - quantile`` of its total: a rest phase adds
    next to nothing to ``E`` (its speed is noise, two orders of magnitude
    below a reach's), so the span does not depend on how long the recording
    rested before or after, nor on a speed threshold tuned to the noise.

    Parameters
    ----------
    trials : PaddedTrials
    quantile : float
        In (0, 0.5).

    Returns
    -------
    start_s, end_s : array, shape (n_trials,)
        Trial time (s, from its first sample); the whole span for a trial that does not move.
    """
    power = joint_speed_squared(trials)
    # Each trial's own cumulative sum: a trial's span must not depend on which
    # trials share its batch (one sum over the batch would round by what came before).
    first, n_frames = np.asarray(trials.offsets), np.asarray(trials.n_frames)
    energies = [np.cumsum(power[a : a + n]) for a, n in zip(first, n_frames, strict=True)]
    total = np.array([e[-1] if e.size else 0.0 for e in energies])
    moving = total > 0

    def crossing(fraction: float) -> FloatArray:
        """Trial time (s) at which the cumulative energy reaches ``fraction`` of the total (linear between frames)."""
        pos = np.zeros(len(energies))
        for i, e in enumerate(energies):
            if not moving[i]:
                continue
            target = fraction * total[i]
            j = int(np.clip(np.searchsorted(e, target, side="left"), 0, e.size - 1))  # first frame at or above it
            if j == 0:
                continue
            lo = e[j - 1]
            step = e[j] - lo
            pos[i] = (j - 1) + ((target - lo) / step if step > 0 else 1.0)  # frames from the trial's first
        return pos * trials.dt_s

    start = np.where(moving, crossing(quantile), 0.0)
    end = np.where(moving, crossing(1.0 - quantile), trials.duration_s)
    return start, end


def _residual(
    trials: PaddedTrials,
    ref: FloatArray,
    t_fit: FloatArray,
    log_s: FloatArray,
    shift: FloatArray,
    jac: bool,
    remove_offset: bool = False,
    rows: np.ndarray | None = None,
) -> tuple[FloatArray, tuple[FloatArray, FloatArray] | None]:
    """Eq. 4 residual ``q_i(S t - T) - q_ref(t)`` (n, m, 7) and its two Jacobian columns.

    ``ref`` (n, m, 7) and ``t_fit`` (n, m) are each trial's reference samples
    and times. The columns are d/d(log S) = q_i'(s) S t and d/dT = -q_i'(s),
    each (n, m, 7).
    With ``remove_offset`` each joint's mean residual over the window is
    subtracted (the optimal constant offset, eliminated in closed form), and
    the Jacobian columns likewise.
    """
    s_val = np.exp(log_s)
    s = s_val[:, None] * t_fit - shift[:, None]
    q, dq = trials.evaluate(s, with_derivative=jac, rows=rows)
    r = q - ref
    if remove_offset:
        r = r - r.mean(axis=1, keepdims=True)
    if not jac:
        return r, None
    assert dq is not None  # evaluated with the derivative
    ja, jb = dq * (s_val[:, None, None] * t_fit[..., None]), -dq
    if remove_offset:
        ja = ja - ja.mean(axis=1, keepdims=True)
        jb = jb - jb.mean(axis=1, keepdims=True)
    return r, (ja, jb)


def fit_affine_warps(
    reference: FloatArray | list[FloatArray],
    ref_dt_s: float | list[float],
    trials: PaddedTrials,
    settings: NormalizeConfig,
    *,
    ref_index: np.ndarray | None = None,
    n_iter: int = 30,
    tol: float = 1e-4,
    grid_stretch: int = 7,
    grid_shift: int = 9,
) -> AffineWarps:
    """Solve eq. 4 for many trials at once (all groups in one batch).

    Strategy: a coarse grid search over ``(S, T)`` around an initial warp
    (eq. 4 is not convex in ``S, T``: a local method alone can lock onto a
    wrong sub-movement), then Levenberg-Marquardt on ``(log S, T)`` for all
    trials simultaneously (batched closed-form 2x2 normal equations; ``log S``
    keeps ``S > 0``).

    The initial warp (``settings.initial_warp``) is, by default
    (``movement``), the affine map of the reference's movement span onto the
    trial's (:func:`movement_spans`): ``S_0 = w_i / w_ref`` with ``w`` the
    spans' lengths, ``T_0`` lining up their starts. It is itself a warp of
    eq. 4's family ``t -> S t - T``, the one that brings both movements to a
    common length, so the fit then estimates only the residual warp, and
    ``S`` is bounded to ``[S_0 / ratio, S_0 ratio]``. Recorded trials rest
    for as long as the operator let the recording run: with the duration
    ratio as the start (``duration``, the earlier method) two reaches of
    equal speed but different rest would start at a wrong stretch, and a
    reach twice as slow as the reference in an equally long recording would
    need ``S`` at twice the duration ratio, the edge of its bounds.
    Hand-written rather than ``scipy.optimize.least_squares`` per trial
    because the batched form is one numpy pass per iteration for thousands
    of trials.

    Parameters
    ----------
    reference : array, shape (n_ref_frames, 7), or list of such arrays
        :math:`q_{ref}` (rad) sampled every ``ref_dt_s`` from t = 0; one, or
        one per group with ``ref_index`` giving each trial's.
    ref_dt_s : float or list of float
        Reference sample period(s) (s).
    trials : PaddedTrials
        The trials to align.
    settings : NormalizeConfig
        Uses ``n_fit`` (reference times at which eq. 4's norm is evaluated),
        ``initial_warp`` and ``movement_quantile`` (the initial warp, above),
        ``max_stretch_ratio`` (``S`` stays within ``[S_0 / ratio, S_0 * ratio]``
        with ``S_0`` the initial warp's stretch),
        ``flat_tol_rad`` (a reference in which no joint moves this much is
        refused, eq. 4 being then indifferent to ``S, T``:
        :class:`FlatReferenceError`) and ``remove_offset`` (compare shapes,
        not postures: a free constant offset per joint is eliminated from
        eq. 4's residual (variable projection), so a subject's own mean
        posture does not bias the timing; see the module docstring).
    ref_index : array of int, shape (n_trials,), optional
        Which reference each trial is aligned to (all to the first if None).
    n_iter, tol : int, float
        Levenberg-Marquardt iterations and step tolerance (log S; T relative
        to the reference duration).
    grid_stretch, grid_shift : int
        Size of the initial grid search.

    Returns
    -------
    AffineWarps
    """
    n_fit, max_stretch_ratio = settings.n_fit, settings.max_stretch_ratio
    flat_tol_rad, remove_offset = settings.flat_tol_rad, settings.remove_offset
    refs = ([np.asarray(reference, dtype=float)] if not isinstance(reference, list)
            else [np.asarray(r, float) for r in reference])
    dts = np.atleast_1d(np.asarray(ref_dt_s, dtype=float))
    if dts.size == 1 and len(refs) > 1:
        dts = np.full(len(refs), dts[0])
    for r, d in zip(refs, dts, strict=True):
        check_reference(r, float(d), flat_tol_rad)
    n = trials.n_frames.size
    ref_index = np.zeros(n, dtype=np.int64) if ref_index is None else np.asarray(ref_index, dtype=np.int64)
    ref_durations = np.array([(r.shape[0] - 1) * d for r, d in zip(refs, dts, strict=True)])
    ref_store = PaddedTrials.from_list(refs, dts)

    def sampled(m: int) -> tuple[FloatArray, FloatArray]:
        """Each trial's reference times (n, m) and samples (n, m, 7)."""
        t = ref_durations[:, None] * np.linspace(0.0, 1.0, m)[None, :]
        q = ref_store.evaluate(t)[0]
        return t[ref_index], q[ref_index]

    t_fit, ref_fit = sampled(n_fit)
    t_coarse, ref_coarse = sampled(max(20, n_fit // 3))
    ref_dur = ref_durations[ref_index]
    dur = trials.duration_s
    if settings.initial_warp == InitialWarp.movement:
        # The reference's movement span [a_r, b_r] onto the trial's [a_i, b_i]:
        # S_0 = w_i / w_r, and the spans' midpoints coincide (S m_r - T = m_i).
        a_i, b_i = movement_spans(trials, settings.movement_quantile)
        a_r, b_r = (x[ref_index] for x in movement_spans(ref_store, settings.movement_quantile))
        width, ref_width = b_i - a_i, b_r - a_r
        usable = (width > 0) & (ref_width > 0)
        r0 = np.where(usable, width / np.where(usable, ref_width, 1.0), dur / ref_dur)
        mid = np.where(usable, 0.5 * (a_i + b_i), 0.5 * dur)
        ref_mid = np.where(usable, 0.5 * (a_r + b_r), 0.5 * ref_dur)
        scale = np.where(usable, width, dur)
    else:
        # The whole reference onto the whole trial (centres matched).
        r0, mid, ref_mid, scale = dur / ref_dur, 0.5 * dur, 0.5 * ref_dur, dur
        usable = np.zeros(n, dtype=bool)
    shift0 = r0 * ref_mid - mid
    lo_log, hi_log = np.log(r0 / max_stretch_ratio), np.log(r0 * max_stretch_ratio)

    # Coarse search: stretches around r0; shifts placing the reference's
    # centre (of its movement, or of its window) at different points around the
    # trial's. Evaluated on a coarser reference grid.
    ratios = np.exp(np.linspace(-np.log(1.4), np.log(1.4), grid_stretch))
    centres = np.linspace(-0.25, 0.25, grid_shift)
    best_cost = np.full(n, np.inf)
    best_log_s = np.log(r0)
    best_shift = shift0
    for a in ratios:
        s_val = r0 * a
        for c in centres:
            shift = s_val * ref_mid - mid - c * scale
            r, _ = _residual(trials, ref_coarse, t_coarse, np.log(s_val), shift, jac=False, remove_offset=remove_offset)
            cost = np.sum(r**2, axis=(1, 2))
            better = cost < best_cost
            best_cost = np.where(better, cost, best_cost)
            best_log_s = np.where(better, np.log(s_val), best_log_s)
            best_shift = np.where(better, shift, best_shift)

    # Levenberg-Marquardt, per-trial damping; converged trials leave the
    # active set, so late iterations only touch the few slow ones.
    log_s, shift = best_log_s.copy(), best_shift.copy()
    r, _ = _residual(trials, ref_fit, t_fit, log_s, shift, jac=False, remove_offset=remove_offset)
    cost = np.sum(r**2, axis=(1, 2))
    lam = np.full(n, 1e-3)
    active = np.arange(n)
    for _ in range(n_iter):
        if active.size == 0:
            break
        a_ = active
        r, jacobian = _residual(
            trials, ref_fit[a_], t_fit[a_], log_s[a_], shift[a_], jac=True, remove_offset=remove_offset, rows=a_
        )
        assert jacobian is not None  # jac=True
        ja, jb = jacobian
        # Batched 2x2 normal equations (J^T J + lam diag) step = -J^T r.
        aa, ab, bb = (np.sum(x * y, axis=(1, 2)) for x, y in ((ja, ja), (ja, jb), (jb, jb)))
        ra, rb = np.sum(ja * r, axis=(1, 2)), np.sum(jb * r, axis=(1, 2))
        a11, a22 = aa * (1 + lam[a_]) + 1e-12, bb * (1 + lam[a_]) + 1e-12
        det = a11 * a22 - ab * ab
        step_u = -(a22 * ra - ab * rb) / det
        step_t = -(a11 * rb - ab * ra) / det
        new_log_s = np.clip(log_s[a_] + step_u, lo_log[a_], hi_log[a_])
        new_shift = shift[a_] + step_t
        r_new, _ = _residual(
            trials, ref_fit[a_], t_fit[a_], new_log_s, new_shift, jac=False, remove_offset=remove_offset, rows=a_
        )
        cost_new = np.sum(r_new**2, axis=(1, 2))
        old_cost = cost[a_]
        accept = cost_new < old_cost
        log_s[a_] = np.where(accept, new_log_s, log_s[a_])
        shift[a_] = np.where(accept, new_shift, shift[a_])
        lam[a_] = np.where(accept, lam[a_] / 3.0, lam[a_] * 4.0)
        cost[a_] = np.where(accept, cost_new, cost[a_])
        # Converged: the step is tiny (tol in log S, i.e. relative stretch, and
        # tol x reference duration in T), or an accepted step no longer helps.
        small = (np.abs(step_u) < tol) & (np.abs(step_t) < tol * ref_dur[a_])
        small |= accept & (old_cost - cost_new <= 1e-10 * old_cost)
        active = a_[~(small | (lam[a_] > 1e10))]

    stretch = np.exp(log_s)
    extrap, coverage = warp_window_stats(stretch, shift, ref_dur, dur)
    rms = np.sqrt(cost / (n_fit * N_JOINTS))
    at_bound = (log_s <= lo_log + 1e-9) | (log_s >= hi_log - 1e-9)
    r_init, _ = _residual(trials, ref_fit, t_fit, np.log(r0), shift0, jac=False, remove_offset=remove_offset)
    extrap_init, coverage_init = warp_window_stats(r0, shift0, ref_dur, dur)
    spread = np.sqrt(np.mean((ref_fit - ref_fit.mean(axis=1, keepdims=True)) ** 2, axis=(1, 2)))
    return AffineWarps(
        stretch=stretch, shift_s=shift, rms_rad=rms, extrapolated_fraction=extrap, coverage=coverage, at_bound=at_bound,
        initial_stretch=r0, initial_shift_s=shift0, initial_rms_rad=np.sqrt(np.mean(r_init**2, axis=(1, 2))),
        initial_extrapolated_fraction=extrap_init, initial_coverage=coverage_init, initial_from_movement=usable,
        reference_spread_rad=spread,
    )


def apply_affine_warps(
    trials: PaddedTrials, stretch: FloatArray, shift_s: FloatArray, ref_duration_s: float | FloatArray,
    t_norm: FloatArray,
) -> FloatArray:
    """Resample warped trials on normalised time (``ref_duration_s``: one, or one per trial).

    Returns
    -------
    array, shape (n_trials, n_samples, 7)
        :math:`q_i(S_i\\, t_{norm} t_{ref} - T_i)` (rad).
    """
    s = stretch[:, None] * (t_norm[None, :] * np.reshape(ref_duration_s, (-1, 1))) - shift_s[:, None]
    return trials.evaluate(s)[0]


def choose_reference(durations_s: FloatArray, keys: list[TrialKey], eligible: np.ndarray) -> int:
    """Index of the reference trial: median duration among ``eligible`` trials.

    With an even count the lower median is taken; ties go to the lowest key.
    Returns -1 when no trial is eligible.
    """
    idx = np.flatnonzero(eligible)
    if idx.size == 0:
        return -1
    order = sorted(idx, key=lambda i: (durations_s[i], keys[i]))
    return int(order[(len(order) - 1) // 2])


def _affine_fit(t_ref_s: FloatArray, t_trial_s: FloatArray) -> tuple[float, float]:
    """Least-squares ``t_trial = S t_ref - T`` of a warping path; returns (S, T)."""
    a = np.stack([t_ref_s, -np.ones_like(t_ref_s)], axis=1)
    (s, t), *_ = np.linalg.lstsq(a, t_trial_s, rcond=None)
    return float(s), float(t)


@dataclass(frozen=True)
class NonlinearWarps:
    """Normalised curves from DTW or elastic registration, and their affine summary.

    Attributes
    ----------
    curves : array, shape (n_trials, n_samples, 7)
        Normalised trajectories (rad) on ``t_norm``.
    stretch, shift_s : array, shape (n_trials,)
        Least-squares affine fit ``t_trial = S t - T`` of each warping function,
        so the per-trial columns mean the same as with the affine method.
    """

    curves: FloatArray
    stretch: FloatArray
    shift_s: FloatArray
    extra: dict = field(default_factory=dict)


def dtw_normalize(
    reference: FloatArray,
    ref_dt_s: float,
    curves: list[FloatArray],
    dt_s: FloatArray,
    t_norm: FloatArray,
    settings: NormalizeConfig,
) -> NonlinearWarps:
    """Full multivariate dynamic time warping (dtaidistance, C implementation).

    Each trial is matched to the reference frame by frame (7-D Euclidean
    local cost); at every reference frame the trial samples matched to it are
    averaged, giving the trial on the reference's time base, which is then
    resampled on ``t_norm``. Trials are processed one by one: DTW has no
    batched form, but each alignment is a compiled dynamic programme.

    Parameters
    ----------
    settings : NormalizeConfig
        Uses ``dtw_window_fraction``: the Sakoe-Chiba band as a fraction of
        the longer series (None: no band).
    """
    from dtaidistance import dtw_ndim

    window_fraction = settings.dtw_window_fraction
    reference = np.ascontiguousarray(reference, dtype=np.double)
    n_ref = reference.shape[0]
    t_ref = np.arange(n_ref) * ref_dt_s
    ref_duration = t_ref[-1]
    out = np.empty((len(curves), t_norm.size, N_JOINTS))
    stretch = np.empty(len(curves))
    shift = np.empty(len(curves))
    for i, c in enumerate(curves):
        c = np.ascontiguousarray(c, dtype=np.double)
        kwargs = {}
        if window_fraction is not None:
            kwargs["window"] = max(2, int(window_fraction * max(n_ref, c.shape[0])))
        path = np.asarray(dtw_ndim.warping_path(reference, c, use_c=True, **kwargs))
        ri, ci = path[:, 0], path[:, 1]
        counts = np.bincount(ri, minlength=n_ref)
        sums = np.stack([np.bincount(ri, weights=c[ci, j], minlength=n_ref) for j in range(N_JOINTS)], axis=1)
        on_ref = sums / counts[:, None]  # the mean of the trial samples matched to each reference frame
        for j in range(N_JOINTS):
            out[i, :, j] = np.interp(t_norm * ref_duration, t_ref, on_ref[:, j])
        stretch[i], shift[i] = _affine_fit(t_ref[ri], ci * dt_s[i])
    return NonlinearWarps(curves=out, stretch=stretch, shift_s=shift)


def elastic_normalize(
    reference: FloatArray,
    ref_dt_s: float,
    curves: list[FloatArray],
    dt_s: FloatArray,
    t_norm: FloatArray,
    settings: NormalizeConfig,
) -> NonlinearWarps:
    """Fisher-Rao elastic registration (scikit-fda) of every trial to the reference.

    scikit-fda registers univariate curves only, and warping the seven joints
    independently would break their coupling, so one warping function per
    trial is computed on a scalar *driver*: the trial's joint trajectory
    projected on the reference's dominant direction of joint motion (first
    principal direction of its postures). The same warp is applied to all
    seven joints. Trials are first mapped linearly onto the reference's
    duration (``S = d_i / d_ref``, ``T = 0``). ``settings.elastic_penalty``
    is scikit-fda's warping penalty.
    """
    import skfda
    from skfda.preprocessing.registration import FisherRaoElasticRegistration

    reference = np.asarray(reference, dtype=float)
    ref_duration = (reference.shape[0] - 1) * ref_dt_s
    padded = PaddedTrials.from_list(curves, dt_s)
    r0 = padded.duration_s / ref_duration
    linear = apply_affine_warps(padded, r0, np.zeros(len(curves)), ref_duration, t_norm)  # (n, k, 7)
    ref_padded = PaddedTrials.from_list([reference], np.array([ref_dt_s]))
    ref_grid = apply_affine_warps(ref_padded, np.ones(1), np.zeros(1), ref_duration, t_norm)[0]
    centred = ref_grid - ref_grid.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    direction = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
    driver = linear @ direction  # (n, k)
    template = skfda.FDataGrid((ref_grid @ direction)[None, :], t_norm)
    reg = FisherRaoElasticRegistration(template=template, penalty=settings.elastic_penalty)
    reg.fit_transform(skfda.FDataGrid(driver, t_norm))
    gamma = reg.warping_.data_matrix[..., 0]  # (n, k): registered(t) = linear(gamma(t))
    out = np.empty_like(linear)
    for i in range(len(curves)):
        for j in range(N_JOINTS):
            out[i, :, j] = np.interp(gamma[i], t_norm, linear[i, :, j])
    stretch = np.empty(len(curves))
    shift = np.empty(len(curves))
    for i in range(len(curves)):
        # trial time of reference time t: r0 * t_ref * gamma(t / t_ref)
        stretch[i], shift[i] = _affine_fit(t_norm * ref_duration, r0[i] * ref_duration * gamma[i])
    return NonlinearWarps(curves=out, stretch=stretch, shift_s=shift, extra={"gamma": gamma})


@dataclass(frozen=True)
class NormalizedTrials:
    """Every accepted trial on the common grid, with its warp.

    Attributes
    ----------
    keys : list of TrialKey
        In key order.
    t_norm : array, shape (n_samples,)
        Normalised time in [0, 1].
    curves : array, shape (n_trials, n_samples, 7)
        Normalised joint trajectories (rad).
    stretch, shift_s, rms_rad : array, shape (n_trials,)
        Eq. 4's ``S_i``, ``T_i`` (s) and the RMS residual against the
        reference (rad; NaN for methods other than ``affine``).
    reference_duration_s : array, shape (n_trials,)
        Duration of the reference the trial was aligned to (s).
    references : dict
        Group name (``task-05`` or ``all``) -> key of the reference trial.
    rejected : list of Rejected
        The trials whose warp is unusable (``warp_out_of_range``,
        ``shape_mismatch``, ``flat_reference``, ``non_finite``).
    movement_warp_keys : list of TrialKey
        Kept trials whose eq. 4 fit was unusable and which took the movement
        span warp instead (affine method only).
    """

    keys: list[TrialKey]
    t_norm: FloatArray
    curves: FloatArray
    stretch: FloatArray
    shift_s: FloatArray
    rms_rad: FloatArray
    reference_duration_s: FloatArray
    references: dict[str, TrialKey]
    rejected: list[Rejected]
    movement_warp_keys: list[TrialKey] = field(default_factory=list)


def _resample_reference(curve: FloatArray, t_norm: FloatArray, n_frames: int) -> FloatArray:
    """A normalised curve (n_samples, 7) sampled back at a reference's ``n_frames``."""
    t = np.linspace(0.0, 1.0, n_frames)
    return np.stack([np.interp(t, t_norm, curve[:, j]) for j in range(N_JOINTS)], axis=1)


def _accepted_warps(warps: AffineWarps,
                    c: NormalizeConfig) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """The warp each trial keeps, and whether it is kept.

    A fit of eq. 4 is unusable when its window pokes too far out of the trial
    (``max_extrapolated_fraction``), covers too little of it (``min_coverage``)
    or ends on its stretch bound (no interior minimum: eq. 4's cost does not
    determine the timing, as for two repetitions whose joints move alike but
    in different proportions, where it only keeps falling as the window
    shrinks). With ``initial_warp=movement`` such a trial takes the movement
    span warp instead: an affine warp of eq. 4's family too, it maps the
    trial's movement onto the reference's, which is all the timing a flat
    cost leaves. That warp is not held to the window checks: by construction
    the reference's movement falls on the trial's, and what its window reads
    outside the trial is the reference's rest, against the trial's held rest
    posture (a slower reach in a recording that rested less). Last, a
    trial whose residual is larger than ``max_shape_residual`` times its
    reference's spread (:attr:`AffineWarps.shape_residual`: its shape matches
    the reference's no better than a constant posture would) is not kept.

    Returns
    -------
    stretch, shift_s, rms_rad : array, shape (n,)
    keep : array of bool, shape (n,)
    fallback : array of bool, shape (n,)
        The trial kept the movement span warp.
    """
    def window_ok(extrap: FloatArray, coverage: FloatArray) -> np.ndarray:
        return (extrap <= c.max_extrapolated_fraction) & (coverage >= c.min_coverage)

    fitted = window_ok(warps.extrapolated_fraction, warps.coverage) & ~warps.at_bound
    fallback = ~fitted & warps.initial_from_movement & (c.initial_warp == InitialWarp.movement)
    stretch = np.where(fallback, warps.initial_stretch, warps.stretch)
    shift = np.where(fallback, warps.initial_shift_s, warps.shift_s)
    rms = np.where(fallback, warps.initial_rms_rad, warps.rms_rad)
    shape = rms / np.maximum(warps.reference_spread_rad, 1e-12)
    keep = (fitted | fallback) & (shape <= c.max_shape_residual)
    return stretch, shift, rms, keep, fallback


def _warp_rejections(warps: AffineWarps, c: NormalizeConfig, keep: np.ndarray, fallback: np.ndarray,
                     keys: list[TrialKey]) -> list[Rejected]:
    """A rejection, with its reason, for every trial :func:`_accepted_warps` did not keep."""
    out = []
    limits = (f"normalize.max_extrapolated_fraction={c.max_extrapolated_fraction}, "
              f"normalize.min_coverage={c.min_coverage}, normalize.max_stretch_ratio={c.max_stretch_ratio}")
    window_ok = (warps.extrapolated_fraction <= c.max_extrapolated_fraction) & (warps.coverage >= c.min_coverage)
    for i in np.flatnonzero(~keep):
        k = keys[i]
        if (window_ok[i] and not warps.at_bound[i]) or fallback[i]:
            which = "the movement span warp" if fallback[i] else "the eq. 4 warp"
            rms = warps.initial_rms_rad[i] if fallback[i] else warps.rms_rad[i]
            out.append(Rejected(
                k, "shape_mismatch",
                f"{trial_label(k)}: after {which} its RMS residual {rms:.3f} rad is "
                f"{rms / max(warps.reference_spread_rad[i], 1e-12):.2f} times the reference's spread about its mean "
                f"({warps.reference_spread_rad[i]:.3f} rad; "
                f"limit normalize.max_shape_residual={c.max_shape_residual}): its shape does not match the task's",
            ))
            continue
        detail = (
            f"{trial_label(k)}: eq. 4 warp S={warps.stretch[i]:.3f}, T={warps.shift_s[i]:.3f} s maps "
            f"{warps.extrapolated_fraction[i]:.0%} of the reference window outside the trial and covers "
            f"{warps.coverage[i]:.0%} of it"
            + (", S on its normalize.max_stretch_ratio bound" if warps.at_bound[i] else "")
        )
        if c.initial_warp == InitialWarp.movement:
            detail += "; no movement span to fall back on (the trial or its reference does not move)"
        out.append(Rejected(k, "warp_out_of_range", f"{detail} (limits {limits})"))
    return out


def group_of(key: TrialKey, reference: Reference | str) -> str:
    """The reference group of a trial: ``task-05`` (``per_task``) or ``all`` (``global``)."""
    return f"task-{key[1]:02d}" if reference == Reference.per_task else "all"


def choose_references(durations_s: dict[TrialKey, float], settings: NormalizeConfig) -> dict[str, TrialKey]:
    """Each group's reference trial (:func:`choose_reference`), from every trial's duration alone.

    Parameters
    ----------
    durations_s : dict of TrialKey to float
        Duration (s) of every trial that passed
        :func:`pipeline.stages.normalize.joint_trials.clean_trial`; only these
        decide the references, so they can be chosen before any trial's
        samples are aligned (the normalize stage reads the data twice, subject
        by subject, instead of holding it).
    settings : NormalizeConfig
        Uses ``reference`` (one group per task, or one for all).

    Returns
    -------
    dict of str to TrialKey
        Group name -> key of its reference trial, groups in name order.
    """
    by_group: dict[str, list[TrialKey]] = {}
    for key in sorted(durations_s):
        by_group.setdefault(group_of(key, settings.reference), []).append(key)
    references = {}
    for name in sorted(by_group):
        keys = by_group[name]
        durations = np.array([durations_s[k] for k in keys])
        references[name] = keys[choose_reference(durations, keys, np.ones(len(keys), dtype=bool))]
    return references


def align_trials(trials: list[JointTrial], references: dict[str, JointTrial],
                 settings: NormalizeConfig) -> NormalizedTrials:
    """One alignment of ``trials`` to their groups' references (eq. 4, or DTW / elastic).

    Each trial's result depends only on the trial and its reference (the
    batched fit treats every trial on its own), so the trials of a dataset may
    be aligned all at once or in any split (e.g. subject by subject) with the
    same bits.

    Parameters
    ----------
    trials : list of JointTrial
        Cleaned trials, each of a group in ``references``.
    references : dict of str to JointTrial
        Group name (:func:`group_of`) -> reference trajectory (a trial, or a
        refined mean: :class:`ReferenceMeans`); its ``key`` names it in the
        rejections.
    settings : NormalizeConfig

    Returns
    -------
    NormalizedTrials
        The accepted trials in key order, ``references`` the keys of the
        batch's groups, ``rejected`` those whose warp is unusable
        (``warp_out_of_range``, ``shape_mismatch``, ``flat_reference``,
        ``non_finite``; :func:`_accepted_warps`), ``movement_warp_keys`` the
        trials that kept the movement span warp.
    """
    c = settings
    rejected: list[Rejected] = []
    t_norm = np.linspace(0.0, 1.0, c.n_samples)
    by_group: dict[str, list[JointTrial]] = {}
    for tr in sorted(trials, key=lambda tr: tr.key):
        by_group.setdefault(group_of(tr.key, c.reference), []).append(tr)
    members, ref_trials = [], []
    for name in sorted(by_group):
        group = by_group[name]
        ref = references[name]
        try:
            check_reference(ref.q_rad, ref.dt_s, c.flat_tol_rad)
        except ValueError as exc:
            # tuple(): the key as "(1, 2, 3)", as this detail has always read.
            detail = f"group {name}: reference trial {tuple(ref.key)}: {exc}"
            rejected += [Rejected(tr.key, "flat_reference", detail) for tr in group]
            continue
        members.append(group)
        ref_trials.append(ref)
    flat_trials = [tr for group in members for tr in group]
    group_index = (np.concatenate([np.full(len(g), i) for i, g in enumerate(members)]).astype(np.int64) if members
                   else np.zeros(0, np.int64))
    n = len(flat_trials)
    ref_curves = [r.q_rad for r in ref_trials]
    ref_dts = [r.dt_s for r in ref_trials]
    ref_durations = np.array([r.duration_s for r in ref_trials])
    curves_list = [tr.q_rad for tr in flat_trials]
    dts = np.array([tr.dt_s for tr in flat_trials])
    keep = np.ones(n, dtype=bool)
    out = np.empty((n, t_norm.size, N_JOINTS))
    stretch, shift, rms = np.empty(n), np.empty(n), np.full(n, np.nan)
    warps = None
    fallback = np.zeros(n, dtype=bool)
    if n and c.method == Method.affine:
        padded = PaddedTrials.from_list(curves_list, dts)
        warps = fit_affine_warps(ref_curves, ref_dts, padded, c, ref_index=group_index)
        stretch, shift, rms, keep, fallback = _accepted_warps(warps, c)
        out = apply_affine_warps(padded, stretch, shift, ref_durations[group_index], t_norm)
    elif n:
        for g in range(len(members)):
            idx = np.flatnonzero(group_index == g)
            if c.method == Method.dtw:
                res = dtw_normalize(ref_curves[g], ref_dts[g], [curves_list[i] for i in idx], dts[idx], t_norm, c)
            elif c.method == Method.elastic:
                res = elastic_normalize(ref_curves[g], ref_dts[g], [curves_list[i] for i in idx], dts[idx], t_norm, c)
            else:  # the config's Method enum rejects this at start-up
                raise ValueError(f"unknown normalize.method {c.method!r}")
            out[idx], stretch[idx], shift[idx] = res.curves, res.stretch, res.shift_s
    if warps is not None:
        rejected += _warp_rejections(warps, c, keep, fallback, [tr.key for tr in flat_trials])
    finite = np.all(np.isfinite(out), axis=(1, 2))
    for i in np.flatnonzero(keep & ~finite):
        k = flat_trials[i].key
        rejected.append(Rejected(k, "non_finite", f"{trial_label(k)}: normalised curve is not finite"))
    keep &= finite
    sel = np.flatnonzero(keep)
    order = np.array(sorted(sel, key=lambda i: flat_trials[i].key), dtype=np.int64)
    return NormalizedTrials(
        keys=[flat_trials[i].key for i in order],
        t_norm=t_norm,
        curves=out[order] if order.size else np.empty((0, t_norm.size, N_JOINTS)),
        stretch=stretch[order],
        shift_s=shift[order],
        rms_rad=rms[order],
        reference_duration_s=ref_durations[group_index[order]] if order.size else np.empty(0),
        references={name: references[name].key for name in sorted(by_group)},
        rejected=rejected,
        movement_warp_keys=sorted(flat_trials[i].key for i in np.flatnonzero(keep & fallback)),
    )


class ReferenceMeans:
    """The refined references of ``normalize.reference_iterations``: each group's mean aligned trial.

    Fed the accepted trials of one alignment pass in key order, batch after
    batch (:meth:`add`); :meth:`references` then gives each group's mean curve
    sampled back at its reference's own frames (a Procrustes-style
    refinement). The sum runs row by row in key order, which is how numpy's
    ``mean(axis=0)`` over the group's trials adds them, so a split into
    batches changes no bit.
    """

    def __init__(self) -> None:
        self._sums: dict[str, FloatArray] = {}
        self._counts: dict[str, int] = {}

    def add(self, result: NormalizedTrials, settings: NormalizeConfig) -> None:
        """Add the accepted trials of one batch (``result`` of :func:`align_trials`)."""
        for key, curve in zip(result.keys, result.curves, strict=True):
            group = group_of(key, settings.reference)
            if group in self._sums:
                self._sums[group] = self._sums[group] + curve
                self._counts[group] += 1
            else:
                self._sums[group] = curve.copy()
                self._counts[group] = 1

    def references(self, current: dict[str, JointTrial], t_norm: FloatArray) -> dict[str, JointTrial]:
        """The next pass's references: each group's mean, or ``current`` for a group with no accepted trial."""
        refined = dict(current)
        for group, total in self._sums.items():
            ref = current[group]
            mean = total / self._counts[group]
            refined[group] = JointTrial(key=ref.key, q_rad=_resample_reference(mean, t_norm, ref.q_rad.shape[0]),
                                        dt_s=ref.dt_s)
        return refined


def normalize_trials(trials: list[JointTrial], settings: NormalizeConfig) -> NormalizedTrials:
    """Normalise cleaned trials (:class:`pipeline.stages.normalize.joint_trials.JointTrial`), all in memory.

    Trials are grouped (one group per task, or one for all), each group's
    reference is chosen (:func:`choose_references`), and every trial is
    aligned to its group's reference (:func:`align_trials`: for ``affine`` all
    groups in one batched :func:`fit_affine_warps` call, for ``dtw`` /
    ``elastic`` group by group). With ``reference_iterations`` > 0 each
    group's reference is then replaced by the mean of its aligned (accepted)
    trials (:class:`ReferenceMeans`) and the alignment repeated. The
    normalize stage runs the same steps subject by subject.

    Parameters
    ----------
    trials : list of JointTrial
        Trials that passed :func:`pipeline.stages.normalize.joint_trials.clean_trial`.
    settings : NormalizeConfig
        The ``normalize`` section of the config.

    Returns
    -------
    NormalizedTrials
        The accepted trials, and in ``rejected`` those whose warp is unusable
        (``warp_out_of_range``, ``shape_mismatch``, ``flat_reference``,
        ``non_finite``); ``references`` names every group's reference trial.
    """
    by_key = {tr.key: tr for tr in trials}
    chosen = choose_references({k: tr.duration_s for k, tr in by_key.items()}, settings)
    references = {group: by_key[key] for group, key in chosen.items()}
    t_norm = np.linspace(0.0, 1.0, settings.n_samples)
    for _ in range(settings.reference_iterations):
        means = ReferenceMeans()
        means.add(align_trials(trials, references, settings), settings)
        references = means.references(references, t_norm)
    result = align_trials(trials, references, settings)
    return replace(result, references=chosen)
