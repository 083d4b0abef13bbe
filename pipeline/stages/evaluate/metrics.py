"""How close a generated motion is to the human's: per trial and method.

A method's motion ``q`` and the human segment ``q_h`` are sampled at the same
times ``time_s`` (n,) s (the segment's frames, shifted to start at 0), both
(n, 7) rad. Figures:

* ``joint_rmse_deg``: ``sqrt(mean_{k, j} (q_kj - q_h,kj)^2)`` over the n
  samples and 7 joints, in degrees;
* ``joint_rmse_per_joint_deg`` (7,): the same per joint;
* ``speed_correlation``: Pearson correlation of the joint-speed-norm profiles
  ``||q'(t)||`` and ``||q_h'(t)||`` (central differences for both,
  :func:`~pipeline.stages.evaluate.segments.joint_speed_norm`, so both are
  differentiated alike); NaN if either profile is constant;
* ``start_error_rad``, ``goal_error_rad``: ``max_j |q_j(t_0) - q_h,j(t_0)|``
  and the same at the last sample (the plan stage's definition);
* ``hand_rmse_mm``: ``sqrt(mean_k ||p(q_k) - p(q_h,k)||^2)``, ``p`` the hand
  centre by forward kinematics (:func:`hand_path`, with the subject's
  :class:`~pipeline.core.arm.geometry.ArmGeometry`);
* smoothness (jerk norm, SPARC, speed peaks): :func:`score_motions` takes
  them as a :data:`BatchSmoothness` callable (:func:`trial_metrics` a
  :data:`Smoothness` one); the evaluation's
  (:func:`pipeline.stages.evaluate.protocol.smoothness`, batched) uses the plan
  stage's definitions in :mod:`pipeline.core.motion.humanlike`.

The evaluation scores all methods' motions of a trial at once with
:func:`score_motions`. The one-motion functions (:func:`joint_rmse_deg`,
:func:`speed_correlation`, :func:`hand_rmse_mm`, ...) are the definitions
written out plainly, for a user scoring one motion and for the tests, which
hold the batch to them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import N_JOINTS, ArmGeometry
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.evaluate.segments import joint_speed_norm

#: Hand-centre positions of a batch of poses: q (n, 7) rad -> (n, 3) mm.
HandPath = Callable[[FloatArray], FloatArray]
#: Smoothness figures of one sampled motion: (time_s (n,) s, q (n, 7) rad) -> {name: value}.
Smoothness = Callable[[FloatArray, FloatArray], Mapping[str, object]]
#: The same for k motions on the same times: (time_s (n,) s, q (k, n, 7) rad) -> k mappings.
BatchSmoothness = Callable[[FloatArray, FloatArray], Sequence[Mapping[str, object]]]


def _pair(q: FloatArray, q_human: FloatArray) -> tuple[FloatArray, FloatArray]:
    q = np.asarray(q, dtype=float)
    q_human = np.asarray(q_human, dtype=float)
    if q.shape != q_human.shape or q.ndim != 2 or q.shape[1] != N_JOINTS:
        raise ValueError(f"motion and human segment must both have shape (n, 7), got {q.shape} and {q_human.shape}")
    return q, q_human


def joint_rmse_per_joint_deg(q: FloatArray, q_human: FloatArray) -> FloatArray:
    """RMS over samples of ``q_j - q_h,j`` per joint, shape (7,), deg."""
    q, q_human = _pair(q, q_human)
    return np.degrees(np.sqrt(np.mean((q - q_human) ** 2, axis=0)))


def joint_rmse_deg(q: FloatArray, q_human: FloatArray) -> float:
    """RMS over samples and the 7 joints of ``q - q_h``, deg."""
    q, q_human = _pair(q, q_human)
    return float(np.degrees(np.sqrt(np.mean((q - q_human) ** 2))))


def speed_correlation(time_s: FloatArray, q: FloatArray, q_human: FloatArray,
                      human_speed: FloatArray | None = None) -> float:
    """Pearson correlation of the two joint-speed-norm profiles (dimensionless; NaN if one is constant).

    ``human_speed`` (n,) rad/s: ``joint_speed_norm(time_s, q_human)`` when the caller has it already.
    """
    q, q_human = _pair(q, q_human)
    a = joint_speed_norm(time_s, q)
    b = joint_speed_norm(time_s, q_human) if human_speed is None else np.asarray(human_speed, dtype=float)
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b / den) if den > 0 else float("nan")


def endpoint_errors_rad(q: FloatArray, q_human: FloatArray) -> tuple[float, float]:
    """``(max_j |q_j - q_h,j|`` at the first sample, the same at the last), rad."""
    q, q_human = _pair(q, q_human)
    return float(np.abs(q[0] - q_human[0]).max()), float(np.abs(q[-1] - q_human[-1]).max())


def hand_path(geometry: ArmGeometry) -> HandPath:
    """Hand-centre positions by :func:`pipeline.core.arm.chain.forward_kinematics`: q (n, 7) rad -> (n, 3) mm."""
    return lambda q: forward_kinematics(q, geometry).hand_mm


def hand_rmse_mm(q: FloatArray, q_human: FloatArray, hand: HandPath, human_hand_mm: FloatArray | None = None) -> float:
    """RMS over samples of the hand-centre distance ``||p(q_k) - p(q_h,k)||``, mm.

    ``human_hand_mm`` (n, 3) mm: ``hand(q_human)`` when the caller has it already (one human, several methods).
    """
    q, q_human = _pair(q, q_human)
    human = hand(q_human) if human_hand_mm is None else human_hand_mm
    d = np.asarray(hand(q), dtype=float) - np.asarray(human, dtype=float)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


@dataclass(frozen=True)
class TrialMetrics:
    """One trial and method (units in the module docstring); ``smoothness`` holds the motion's figures."""

    joint_rmse_deg: float
    joint_rmse_per_joint_deg: list[float]
    speed_correlation: float
    start_error_rad: float
    goal_error_rad: float
    hand_rmse_mm: float = float("nan")
    smoothness: dict[str, object] = field(default_factory=dict)


def trial_metrics(
    time_s: FloatArray,
    q: FloatArray,
    q_human: FloatArray,
    *,
    hand: HandPath | None = None,
    human_hand_mm: FloatArray | None = None,
    human_speed: FloatArray | None = None,
    smoothness: Smoothness | None = None,
) -> TrialMetrics:
    """Every figure of the module docstring for one motion against its human segment.

    Parameters
    ----------
    time_s : array, shape (n,)
        Common sample times (s), strictly increasing.
    q, q_human : array, shape (n, 7)
        The method's motion and the human segment (rad).
    hand : callable, optional
        Hand-centre positions (:func:`hand_path`); without it ``hand_rmse_mm`` is NaN.
    human_hand_mm : array, shape (n, 3), optional
        ``hand(q_human)`` (mm), computed once when several motions are scored against one human.
    human_speed : array, shape (n,), optional
        The human's joint-speed norm (rad/s), likewise.
    smoothness : callable, optional
        Smoothness figures of the method's motion (jerk norm, SPARC, speed peaks).
    """
    q, q_human = _pair(q, q_human)
    batch = None if smoothness is None else (lambda t, qs: [smoothness(t, qs[0])])
    return score_motions(time_s, q[None], q_human, hand=hand, human_hand_mm=human_hand_mm, human_speed=human_speed,
                         smoothness=batch)[0]


def score_motions(
    time_s: FloatArray,
    motions: FloatArray,
    q_human: FloatArray,
    *,
    hand: HandPath | None = None,
    human_hand_mm: FloatArray | None = None,
    human_speed: FloatArray | None = None,
    smoothness: BatchSmoothness | None = None,
) -> list[TrialMetrics]:
    """:func:`trial_metrics` of ``k`` motions against one human segment, computed together.

    The evaluation scores every method's motion of a trial on the trial's own sample times, so the
    differences, norms and forward kinematics run once over all of them instead of once per motion.

    Parameters
    ----------
    time_s : array, shape (n,)
        Common sample times (s), strictly increasing.
    motions : array, shape (k, n, 7)
        The motions (rad).
    q_human : array, shape (n, 7)
        The human segment (rad).
    hand, human_hand_mm, human_speed
        As in :func:`trial_metrics`.
    smoothness : callable, optional
        Smoothness figures of the k motions at once (:data:`BatchSmoothness`).
    """
    t = np.asarray(time_s, dtype=float)
    qs = np.asarray(motions, dtype=float)
    q_human = np.asarray(q_human, dtype=float)
    if qs.ndim != 3 or qs.shape[1:] != q_human.shape or q_human.ndim != 2 or q_human.shape[1] != N_JOINTS:
        raise ValueError(f"motions must have shape (k, n, 7) and the human segment (n, 7), got {qs.shape} and "
                         f"{q_human.shape}")
    if t.shape != (qs.shape[1],):
        raise ValueError(f"time_s must have shape ({qs.shape[1]},), got {t.shape}")
    k, n = qs.shape[:2]
    sq = (qs - q_human[None]) ** 2
    per_joint = np.degrees(np.sqrt(np.mean(sq, axis=1)))  # (k, 7)
    overall = np.degrees(np.sqrt(np.mean(sq.reshape(k, -1), axis=1)))
    start = np.abs(qs[:, 0] - q_human[0]).max(axis=1)
    goal = np.abs(qs[:, -1] - q_human[-1]).max(axis=1)
    a = joint_speed_norm(t, qs)  # (k, n)
    b = joint_speed_norm(t, q_human) if human_speed is None else np.asarray(human_speed, dtype=float)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean()
    den = np.sqrt(np.einsum("kn,kn->k", a, a) * (b @ b))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = np.where(den > 0, (a @ b) / np.where(den > 0, den, 1.0), np.nan)
    hand_rmse = np.full(k, np.nan)
    if hand is not None:
        human = hand(q_human) if human_hand_mm is None else np.asarray(human_hand_mm, dtype=float)
        d = np.asarray(hand(qs.reshape(k * n, N_JOINTS)), dtype=float).reshape(k, n, 3) - human[None]
        hand_rmse = np.sqrt(np.mean(np.sum(d**2, axis=2), axis=1))
    smooth = smoothness(t, qs) if smoothness is not None else [{}] * k
    return [TrialMetrics(joint_rmse_deg=float(overall[i]), joint_rmse_per_joint_deg=per_joint[i].tolist(),
                         speed_correlation=float(corr[i]), start_error_rad=float(start[i]),
                         goal_error_rad=float(goal[i]), hand_rmse_mm=float(hand_rmse[i]),
                         smoothness=dict(smooth[i])) for i in range(k)]
