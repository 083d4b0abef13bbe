"""Joint trajectories of synthetic trials: minimum-jerk sub-movements.

A trial is a superposition of sub-movements (Flash & Hogan 1985; Flash &
Henis 1991): each move between key poses is a minimum-jerk step
``delta * s(tau)`` with ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` (bell-shaped
speed, zero velocity and acceleration at both ends); consecutive moves may
overlap in time, which blends them the way people chain reaches and
transports. Manipulations (waving, turning a knob) are smooth oscillations
``A (1 - cos(2 pi c tau)) / 2``, which also start and end at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from pipeline.config.synth import MotionConfig
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.synth.scripts import REST_POSE, Phase


@dataclass(frozen=True)
class SubjectStyle:
    """A subject's own way of moving.

    Attributes
    ----------
    pose_offsets_rad : dict of str to array, shape (7,)
        Offset of each key pose for this subject.
    speed : float
        Overall speed factor (> 1 is faster).
    amplitude : float
        Scale of oscillation amplitudes.
    """

    pose_offsets_rad: dict[str, FloatArray]
    speed: float
    amplitude: float


@dataclass(frozen=True)
class TrialPlan:
    """Sub-movements of one trial, in seconds from the trial's first frame.

    Attributes
    ----------
    q_start_rad : array, shape (7,)
    move_start_s, move_duration_s : array, shape (n_moves,)
    move_delta_rad : array, shape (n_moves, 7)
    osc_start_s, osc_duration_s, osc_cycles : array, shape (n_osc,)
    osc_amplitude_rad : array, shape (n_osc, 7)
    duration_s : float
        Total trial duration, rests included.
    """

    q_start_rad: FloatArray
    move_start_s: FloatArray
    move_duration_s: FloatArray
    move_delta_rad: FloatArray
    osc_start_s: FloatArray
    osc_duration_s: FloatArray
    osc_cycles: FloatArray
    osc_amplitude_rad: FloatArray
    duration_s: float

    def scaled(self, k: float) -> TrialPlan:
        """The same plan with every time multiplied by ``k``."""
        return TrialPlan(
            self.q_start_rad, self.move_start_s * k, self.move_duration_s * k, self.move_delta_rad,
            self.osc_start_s * k, self.osc_duration_s * k, self.osc_cycles, self.osc_amplitude_rad,
            self.duration_s * k,
        )


def minimum_jerk(tau: FloatArray) -> FloatArray:
    """Normalised minimum-jerk position profile ``s(tau)``, 0 before 0 and 1 after 1."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def draw_style(
    rng: np.random.Generator, key_poses: dict[str, FloatArray], cfg: MotionConfig
) -> SubjectStyle:
    """Draw a subject's style (pose offsets, speed, amplitude scale)."""
    offsets = {name: rng.normal(0.0, cfg.pose_sd_subject_rad, N_JOINTS) for name in sorted(key_poses)}
    return SubjectStyle(
        pose_offsets_rad=offsets,
        speed=float(np.exp(rng.normal(0.0, cfg.speed_sd_subject))),
        amplitude=float(np.exp(rng.normal(0.0, cfg.amplitude_sd))),
    )


def plan_trial(
    script: tuple[Phase, ...],
    key_poses: dict[str, FloatArray],
    style: SubjectStyle,
    rng: np.random.Generator,
    cfg: MotionConfig,
    joint_limits_rad: FloatArray,
) -> TrialPlan:
    """Turn a task script into the sub-movements of one repetition.

    Key poses get the subject's offset plus a fresh repetition scatter and are
    clipped to the joint ranges; durations get the subject's and the
    repetition's speed factors and a per-phase scatter; the whole trial is then
    rescaled in time, if needed, to last within ``cfg.duration_range_s``.
    """
    lo, hi = joint_limits_rad[:, 0] + 0.02, joint_limits_rad[:, 1] - 0.02

    def pose(name: str, offset: FloatArray) -> FloatArray:
        q = key_poses[name] + style.pose_offsets_rad[name] + rng.normal(0.0, cfg.pose_sd_rep_rad, N_JOINTS)
        return np.clip(q + offset, lo, hi)

    speed = style.speed * float(np.exp(rng.normal(0.0, cfg.speed_sd_rep)))
    current = pose(REST_POSE, np.zeros(N_JOINTS))
    q_start = current.copy()
    # The config's [low, high] ranges are lists: the casts say they hold two numbers.
    t = float(rng.uniform(*cast("tuple[float, float]", cfg.rest_s)))
    moves: list[tuple[float, float, FloatArray]] = []
    oscs: list[tuple[float, float, float, FloatArray]] = []
    previous_was_move = False
    for phase in script:
        d = phase.duration_s / speed * float(np.exp(rng.normal(0.0, cfg.phase_sd)))
        if phase.is_move:
            assert phase.to is not None  # the script parser gives every move a known target pose
            target = pose(phase.to, phase.offset_rad)
            start = t
            if previous_was_move:
                start -= float(rng.uniform(*cast("tuple[float, float]", cfg.overlap_range))) * min(moves[-1][1], d)
            moves.append((start, d, target - current))
            current = target
            t = start + d
            previous_was_move = True
            continue
        if phase.kind == "manipulate":
            amp = np.zeros(N_JOINTS)
            scale = style.amplitude * float(np.exp(rng.normal(0.0, 0.5 * cfg.amplitude_sd)))
            amp[list(phase.joints)] = np.asarray(phase.amplitude_rad) * scale
            # Keep the oscillation inside the joint ranges.
            amp = np.clip(current + amp, lo, hi) - current
            oscs.append((t, d, float(phase.cycles), amp))
        t += d
        previous_was_move = False
    total = t + float(rng.uniform(*cast("tuple[float, float]", cfg.rest_s)))

    def arr(items: list, i: int, shape: tuple[int, ...]) -> FloatArray:
        return np.array([it[i] for it in items], dtype=float).reshape(shape)

    plan = TrialPlan(
        q_start_rad=q_start,
        move_start_s=arr(moves, 0, (-1,)), move_duration_s=arr(moves, 1, (-1,)),
        move_delta_rad=arr(moves, 2, (-1, N_JOINTS)),
        osc_start_s=arr(oscs, 0, (-1,)), osc_duration_s=arr(oscs, 1, (-1,)),
        osc_cycles=arr(oscs, 2, (-1,)), osc_amplitude_rad=arr(oscs, 3, (-1, N_JOINTS)),
        duration_s=total,
    )
    lo_s, hi_s = cfg.duration_range_s
    if total > hi_s:
        plan = plan.scaled(hi_s / total)
    elif total < lo_s:
        plan = plan.scaled(lo_s / total)
    return plan


def evaluate_plan(plan: TrialPlan, time_s: FloatArray, joint_limits_rad: FloatArray) -> FloatArray:
    """Joint angles of a planned trial at ``time_s`` (shape (n,)); returns (n, 7) rad."""
    t = np.asarray(time_s, dtype=float)[:, None]
    q = np.broadcast_to(plan.q_start_rad, (t.shape[0], N_JOINTS)).copy()
    if plan.move_start_s.size:
        s = minimum_jerk((t - plan.move_start_s) / plan.move_duration_s)  # (n, n_moves)
        q += s @ plan.move_delta_rad
    if plan.osc_start_s.size:
        tau = (t - plan.osc_start_s) / plan.osc_duration_s
        inside = (tau >= 0.0) & (tau <= 1.0)
        wave = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * np.pi * plan.osc_cycles * tau)), 0.0)
        q += wave @ plan.osc_amplitude_rad
    return np.clip(q, joint_limits_rad[:, 0], joint_limits_rad[:, 1])
