"""Generate one synthetic subject: trajectories -> markers in the lab, as Arrow tables.

Random streams are keyed by ``(seed, subject)`` and ``(seed, subject, task,
rep)``, so a subject's data does not depend on which other subjects or tasks
are generated, nor on the order or the process that generates them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.config.synth import SynthConfig
from pipeline.core.markers.models import CHEST_LAYOUT_MM, CHEST_MARKER_NAMES, RigidSupportMarkerModel
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.synth.measurement import chest_trajectory, occlusion_mask, subject_placement, to_lab
from pipeline.stages.synth.motion import draw_style, evaluate_plan, plan_trial
from pipeline.stages.synth.scripts import TaskLibrary
from pipeline.stages.synth.subjects import draw_subject_params

# Stream ids that keep the subject-level draws apart from one another.
_BODY, _STYLE, _PLACEMENT = 1, 2, 3


@dataclass(frozen=True)
class SyntheticTrial:
    """One generated trial (arrays in the lab frame unless named otherwise).

    Attributes
    ----------
    subject, task, rep : int
        The trial's key.
    time_s : array, shape (n,)
        Sample times from 0 (s).
    q_rad : array, shape (n, 7)
        True joint angles.
    markers_mm : array, shape (n, 20, 3)
        16 arm markers then 4 chest markers, lab frame, with noise and NaN gaps.
    arm_points_lab_mm : array, shape (n, 4, 3)
        True shoulder, elbow, wrist and hand centre in the lab (for logging).
    """

    subject: int
    task: int
    rep: int
    time_s: FloatArray
    q_rad: FloatArray
    markers_mm: FloatArray
    arm_points_lab_mm: FloatArray

    @property
    def key(self) -> TrialKey:
        return TrialKey(self.subject, self.task, self.rep)


@dataclass(frozen=True)
class SyntheticSubject:
    """One generated subject: its true model parameters ``params`` (14,) (mm, rad) and its trials."""

    subject: int
    params: FloatArray
    trials: list[SyntheticTrial]


def generate_subject(
    subject: int,
    tasks: list[int],
    reps: int,
    seed: int,
    library: TaskLibrary,
    cfg: SynthConfig,
    model: RigidSupportMarkerModel,
    joint_limits_rad: FloatArray,
) -> SyntheticSubject:
    """Generate every trial of one subject (``reps`` repetitions of each of ``tasks``).

    Every random draw is seeded from ``seed``, the subject and (per trial)
    the task and repetition, so a subject's data does not depend on which
    others are generated, and a trial's not on which other trials are.
    """
    params = draw_subject_params(np.random.default_rng([seed, subject, _BODY]), cfg.subjects)
    style = draw_style(np.random.default_rng([seed, subject, _STYLE]), library.key_poses, cfg.motion)
    heading, origin = subject_placement(np.random.default_rng([seed, subject, _PLACEMENT]), cfg.trunk)
    arm_rates = np.array(
        [cfg.occlusion.hand_rate_per_s if name.startswith("hand") else cfg.occlusion.arm_rate_per_s
         for name in model.marker_names]
        + [cfg.occlusion.chest_rate_per_s] * len(CHEST_MARKER_NAMES)
    )
    supports = list(model.support_slices.values())
    trials = []
    for task in tasks:
        for rep in range(1, reps + 1):
            rng = np.random.default_rng([seed, subject, task, rep])
            plan = plan_trial(library.scripts[task], library.key_poses, style, rng, cfg.motion, joint_limits_rad)
            n = int(np.floor(plan.duration_s * cfg.rate_hz)) + 1
            time_s = np.arange(n) / cfg.rate_hz
            q = evaluate_plan(plan, time_s, joint_limits_rad)
            arm_chest, pose = model.predict_with_pose(q, params)
            R, o = chest_trajectory(time_s, heading, origin, rng, cfg.trunk)
            chest = np.broadcast_to(CHEST_LAYOUT_MM, (n, *CHEST_LAYOUT_MM.shape))
            markers = to_lab(np.concatenate([arm_chest, chest], axis=1), R, o)
            markers = markers + rng.normal(0.0, cfg.noise_mm, markers.shape)
            hidden = occlusion_mask(n, arm_rates, cfg.rate_hz, rng, cfg.occlusion, supports)
            markers[hidden] = np.nan
            trials.append(
                SyntheticTrial(subject, task, rep, time_s, q, markers, to_lab(pose.points_mm, R, o))
            )
    return SyntheticSubject(subject=subject, params=params, trials=trials)
