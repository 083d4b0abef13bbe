"""One subject's identification from its chest-frame markers: EKF, per-trial quality, verdict (no I/O).

Runs the filter of :mod:`pipeline.stages.identify.ekf` over all the subject's
trials in one call (initial states from several starts, the gate adapted to
each trial's marker noise), measures each trial (innovation and residual RMS,
missing and gated samples, the gate, flagged frames) and accepts or rejects it
by what the identification achieved, with a reason:

* a trunk reference marker missing in every frame of the trial (its markers
  are then left out: :func:`pipeline.core.markers.subject.absent_reference`);
* no usable marker at all, or more than ``max_unobserved_fraction`` of the
  frames without one (nothing to identify from);
* more than ``max_clamped_fraction`` of the frames pinned on a joint limit of
  ``D_q`` *and* those frames fitting worse than the subject's trials do (their
  marker residual RMS above ``clamped_residual_ratio`` times the median of the
  subject's trial residuals): the markers show a pose the chain cannot take
  within ``D_q`` (a wrong basin, or a model that does not fit). A pose on a
  limit that explains the markers as well as the subject's other trials is
  kept: on recorded skin-marker data one participant's forearm sits on the
  pronation limit in 25-68 % of the frames of every task, with pinned frames
  fitting as well as free ones (residual ratio 0.6-1.2), because the upper-arm
  cluster under-reads the humerus's axial rotation;
* a marker residual RMS of the smoothed angles above ``max_residual_mm`` (the
  filter diverged, or the markers fit no pose of the chain).

The share of samples the gate left out is reported (``n_gated``) but is no
reason: an adapted gate leaves out what does not fit the trial's own noise,
and what remains is judged by its residual.

With a moving shoulder (:mod:`pipeline.core.markers.shoulder`) the measurement
model of eq. 3 is ``y_k = f(q_k) + b_k + v_k``, ``b_k`` the translation of the
chain's base that the shoulder cluster gives in frame ``k``: a known input,
not a state. Since ``b_k`` does not depend on ``q``, the filter on
``y_k - b_k`` with the fixed-base ``f`` is the same filter (same residuals
``y_k - b_k - f(q_k)``, same Jacobians), so the markers handed to the EKF (and
to its initial fit and residuals) are the measured ones minus ``b_k``
(:func:`pipeline.core.markers.shoulder.markers_for_chain`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from pipeline.config.identify import IdentifyConfig
from pipeline.core.markers.chain import MarkerChain, support_counts
from pipeline.core.markers.models import MarkerModel
from pipeline.core.markers.shoulder import markers_for_chain
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.vocabulary.columns import FLAG_CLAMPED, FLAG_NO_MARKER, FLAG_SUPPORT_MISSING, FLAG_UNCERTAIN
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.identify.ekf import identify_batch, initial_states


@dataclass(frozen=True)
class TrialQuality:
    """One trial's identification quality (a row of ``identify_trials.parquet``; RMS None where no marker was used)."""

    subject: int
    task: int
    rep: int
    n_frames: int
    innovation_rms_mm: float | None  # |y - f(q_k|k-1)| over the used samples
    residual_rms_mm: float | None  # |y - f(q_k)| of the final angles over the used samples
    init_rms_mm: float | None  # residual of the initial least-squares fit
    n_missing: int  # marker samples missing (occluded or no chest fit)
    n_gated: int  # marker samples rejected by the innovation gate
    gate_mm: float  # the gate the trial was filtered with (adapted to its marker noise)
    n_no_marker_frames: int
    n_support_missing_frames: int
    n_clamped_frames: int
    n_uncertain_frames: int
    n_chest_missing_frames: int
    n_chest_interpolated_frames: int  # chest pose bridged across a gap
    accepted: bool


@dataclass(frozen=True)
class AcceptedJoints:
    """The accepted trials' joint angles, trials stacked.

    Attributes
    ----------
    keys : list of TrialKey, length n
    n_frames : array of int, shape (n,)
    time_s : array, shape (N,)
    q_rad : array, shape (N, 7)
        Smoothed (or filtered) angles, inside ``D_q``, never NaN.
    n_markers : array of int, shape (N,)
        Markers used in each frame's update.
    flags : array of uint8, shape (N,)
        Quality bits (:mod:`pipeline.core.vocabulary.columns`).
    """

    keys: list[TrialKey]
    n_frames: np.ndarray
    time_s: FloatArray
    q_rad: FloatArray
    n_markers: np.ndarray
    flags: np.ndarray


@dataclass(frozen=True)
class LoggedTrial:
    """What the recording shows of one trial.

    Attributes
    ----------
    key : TrialKey
    time_s : array, shape (n,)
    markers_mm, predicted_mm : array, shape (n, m, 3)
        Measured markers and the ones the identified model predicts.
    q_rad : array, shape (n, 7)
    innovation_mm : array, shape (n,)
        RMS innovation per frame.
    skeleton_mm : array, shape (n, 4, 3)
        Shoulder, elbow, wrist, hand centre.
    """

    key: TrialKey
    time_s: FloatArray
    markers_mm: FloatArray
    q_rad: FloatArray
    innovation_mm: FloatArray
    predicted_mm: FloatArray
    skeleton_mm: FloatArray


@dataclass(frozen=True)
class SubjectIdentification:
    """A worker's answer for one subject.

    Attributes
    ----------
    subject, n_trials : int
    joints : AcceptedJoints or None
        The accepted trials' joint angles (None when every trial was rejected).
    quality : list of TrialQuality
        One row per trial, accepted or not.
    rejected : list of (TrialKey, str)
        Rejected trials and why.
    logged : list of LoggedTrial
    n_frames : int
        Frames in ``joints``.
    """

    subject: int
    n_trials: int
    joints: AcceptedJoints | None
    quality: list[TrialQuality]
    rejected: list[tuple[TrialKey, str]]
    logged: list[LoggedTrial]
    n_frames: int = 0


def _per_trial_sum(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Sum of ``values`` (n_frames, ...) over each trial's frames."""
    return np.add.reduceat(values, offsets[:-1], axis=0) if len(values) else np.zeros(len(offsets) - 1)


def _flag_frames(flags: np.ndarray, bit: int, offsets: np.ndarray) -> np.ndarray:
    """Frames per trial with ``bit`` set."""
    return _per_trial_sum((flags & bit).astype(bool).astype(np.int64), offsets)


def _verdict(i: int, used: np.ndarray, no_marker: np.ndarray, clamped: np.ndarray, n_frames: np.ndarray,
             residual_rms: np.ndarray, clamped_rms: np.ndarray, typical_rms: float,
             settings: IdentifyConfig) -> str | None:
    """Why trial ``i`` is rejected, or None (see the module docstring).

    ``clamped_rms``: per trial, the marker residual RMS over its frames pinned on
    a joint limit (mm); ``typical_rms``: the median of the subject's trial residuals.
    """
    if used[i] == 0:
        return "no usable marker in any frame"
    if no_marker[i] > settings.max_unobserved_fraction * n_frames[i]:
        return (f"{no_marker[i]} of {n_frames[i]} frames have no usable marker "
                f"(limit identify.max_unobserved_fraction={settings.max_unobserved_fraction})")
    limit_rms = settings.clamped_residual_ratio * typical_rms
    if clamped[i] > settings.max_clamped_fraction * n_frames[i] and not clamped_rms[i] <= limit_rms:
        return (f"the angles sit on a joint limit of D_q in {clamped[i]} of {n_frames[i]} frames "
                f"(limit identify.max_clamped_fraction={settings.max_clamped_fraction}) and fit the markers there "
                f"with {clamped_rms[i]:.1f} mm RMS, above {settings.clamped_residual_ratio:g} x the subject's median "
                f"trial residual {typical_rms:.1f} mm (identify.clamped_residual_ratio): a pose outside D_q, "
                "a wrong start or a model that does not fit")
    if not residual_rms[i] <= settings.max_residual_mm:
        return (f"marker residual RMS {residual_rms[i]:.1f} mm after identification "
                f"(limit identify.max_residual_mm={settings.max_residual_mm}): the filter diverged or the data is bad")
    return None


def _absent_reference_reason(absent: tuple[str, ...]) -> str:
    """Why a trial whose trunk reference markers ``absent`` are missing in every frame is rejected."""
    return (f"trunk reference marker(s) {list(absent)} missing in every frame: the trunk frame would rest on the "
            "other reference markers alone (turned by degrees on a trunk that is not rigid), so the trial has none")


def identify_markers(subject: int, model: MarkerModel, data: SubjectMarkers, params: FloatArray,
                     settings: IdentifyConfig, limits_rad: tuple[FloatArray, FloatArray],
                     log_keys: frozenset[TrialKey]) -> SubjectIdentification:
    """Identify every selected trial of one subject (runs in a worker).

    Parameters
    ----------
    subject : int
    model : MarkerModel
    data : SubjectMarkers
        The subject's chest-frame markers, trials stacked.
    params : array, shape (14,)
        Calibrated ``p_G``.
    settings : IdentifyConfig
        The filter's noise model, the initial fit and the per-trial rejection limits.
    limits_rad : (lower, upper), arrays of shape (7,)
        ``D_q``.
    log_keys : frozenset of TrialKey
        Trials to return for the recording.
    """
    chain = MarkerChain.from_model(model, params)
    y, off = markers_for_chain(data.markers_mm, data.base_motion), data.offsets
    with threadpool_limits(1):
        x0, init_rms = initial_states(y, off, chain, limits_rad, int(settings.initial_frames),
                                      restart_ratio=settings.restart_ratio, trim_mm=settings.gate_mm,
                                      trim_sigmas=settings.gate_sigmas)
        res, d2 = identify_batch(y, off, chain, settings, limits_rad, x0)
    resid = np.where(res.used, d2, 0.0).sum(axis=1)
    n_frames = np.diff(off)
    visible_count = support_counts(y, chain).sum(axis=1)
    used_count = _per_trial_sum(res.n_used.astype(np.int64), off)
    with np.errstate(invalid="ignore", divide="ignore"):
        innovation_rms = np.sqrt(_per_trial_sum(res.innovation_ss_mm2, off) / used_count)
        residual_rms = np.sqrt(_per_trial_sum(resid, off) / used_count)
    no_marker = _flag_frames(res.flags, FLAG_NO_MARKER, off)
    support_missing = _flag_frames(res.flags, FLAG_SUPPORT_MISSING, off)
    pinned = (res.flags & FLAG_CLAMPED).astype(bool)  # frames on a D_q limit
    clamped = _per_trial_sum(pinned.astype(np.int64), off)
    with np.errstate(invalid="ignore", divide="ignore"):
        clamped_rms = np.sqrt(_per_trial_sum(np.where(pinned, resid, 0.0), off)
                              / _per_trial_sum(np.where(pinned, res.n_used, 0).astype(np.int64), off))
    finite = residual_rms[np.isfinite(residual_rms)]
    typical_rms = float(np.median(finite)) if finite.size else float("nan")
    uncertain = _flag_frames(res.flags, FLAG_UNCERTAIN, off)
    missing = _per_trial_sum(model.n_markers - visible_count, off)
    gated = _per_trial_sum(res.n_gated.astype(np.int64), off)
    chest_missing = _per_trial_sum((~data.chest_ok).astype(np.int64), off)
    chest_bridged = _per_trial_sum(data.chest_interpolated.astype(np.int64), off)
    accepted = np.ones(data.n_trials, dtype=bool)
    rejected: list[tuple[TrialKey, str]] = []
    quality: list[TrialQuality] = []
    for i, key in enumerate(data.keys):
        absent = data.reference_absent[i] if data.reference_absent else ()
        reason = _absent_reference_reason(absent) if absent else _verdict(
            i, used_count, no_marker, clamped, n_frames, residual_rms, clamped_rms, typical_rms, settings)
        if reason is not None:
            accepted[i] = False
            rejected.append((TrialKey(*key), reason))
        quality.append(TrialQuality(
            subject=key[0], task=key[1], rep=key[2], n_frames=int(n_frames[i]),
            innovation_rms_mm=float(innovation_rms[i]) if used_count[i] else None,
            residual_rms_mm=float(residual_rms[i]) if used_count[i] else None,
            init_rms_mm=float(init_rms[i]) if np.isfinite(init_rms[i]) else None,
            n_missing=int(missing[i]), n_gated=int(gated[i]), gate_mm=float(res.gate_mm[i]),
            n_no_marker_frames=int(no_marker[i]),
            n_support_missing_frames=int(support_missing[i]), n_clamped_frames=int(clamped[i]),
            n_uncertain_frames=int(uncertain[i]), n_chest_missing_frames=int(chest_missing[i]),
            n_chest_interpolated_frames=int(chest_bridged[i]), accepted=bool(accepted[i]),
        ))
    keep = np.repeat(accepted, n_frames)
    joints = None
    if keep.any():
        joints = AcceptedJoints(
            keys=[TrialKey(*k) for k, ok in zip(data.keys, accepted, strict=True) if ok], n_frames=n_frames[accepted],
            time_s=np.concatenate(data.time_s)[keep], q_rad=res.q_rad[keep], n_markers=res.n_used[keep],
            flags=res.flags[keep],
        )
    logged = []
    for i, key in enumerate(data.keys):
        if key in log_keys and accepted[i]:
            sl = data.trial(i)
            with np.errstate(invalid="ignore", divide="ignore"):
                innov = np.sqrt(res.innovation_ss_mm2[sl] / res.n_used[sl])
            predicted, pose = model.predict_with_pose(res.q_rad[sl], params)
            skeleton = pose.points_mm
            if data.base_motion is not None:  # the chain's base translated by b_k
                predicted = predicted + data.base_motion.offset_mm[sl, None, :]
                skeleton = skeleton + data.base_motion.offset_mm[sl, None, :]
            logged.append(LoggedTrial(TrialKey(*key), data.time_s[i], data.markers_mm[sl], res.q_rad[sl], innov,
                                      predicted, skeleton))
    return SubjectIdentification(subject, data.n_trials, joints, quality, rejected, logged, n_frames=int(keep.sum()))
