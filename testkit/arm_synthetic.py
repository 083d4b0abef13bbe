"""Small synthetic marker trials built from the core model (test helper, no truth files).

Smooth minimum-jerk joint trajectories between random poses inside the joint
limits, markers from :class:`RigidSupportMarkerModel`, a moving chest plate,
Gaussian noise and occlusion gaps. Used by the calibrate/identify/EKF tests
so they do not depend on the synth stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.arm.chain import axis_rotation
from pipeline.core.markers.models import CHEST_LAYOUT_MM, NOMINAL_PARAMS, RigidSupportMarkerModel

LIMITS = np.array(
    [[-3.0, 1.5], [-1.8, 1.6], [-1.7, 1.7], [-0.3, 2.7], [-2.2, 1.2], [-1.3, 1.3], [-0.7, 1.0]]
)
#: Per-parameter spread of the synthetic subjects around the nominal parameters.
PARAM_SPREAD = np.array([20.0, 15.0, 15.0, 15.0, 15.0, 12.0, 0.25, 8.0, 12.0, 0.25, 6.0, 6.0, 0.2, 4.0])


@dataclass
class SynthTrial:
    subject: int
    task: int
    rep: int
    time_s: np.ndarray
    q_rad: np.ndarray  # (n, 7) truth
    arm_lab_mm: np.ndarray  # (n, 16, 3)
    chest_lab_mm: np.ndarray  # (n, 4, 3)
    arm_chest_mm: np.ndarray  # (n, 16, 3) noisy, occluded, chest frame


def subject_params(rng: np.random.Generator) -> np.ndarray:
    return NOMINAL_PARAMS + rng.uniform(-1.0, 1.0, 14) * PARAM_SPREAD


def trajectory(rng: np.random.Generator, n_frames: int, rate_hz: float = 100.0, n_moves: int = 2) -> np.ndarray:
    """Minimum-jerk moves between random poses in the inner part of the limits, (n, 7)."""
    lo, hi = LIMITS[:, 0], LIMITS[:, 1]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    poses = mid + rng.uniform(-0.6, 0.6, (n_moves + 1, 7)) * half
    bounds = np.linspace(0, n_frames, n_moves + 1).astype(int)
    q = np.empty((n_frames, 7))
    for i in range(n_moves):
        a, b = bounds[i], bounds[i + 1]
        s = np.linspace(0.0, 1.0, b - a)[:, None]
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        q[a:b] = poses[i] + (poses[i + 1] - poses[i]) * blend
    return q


def make_trial(
    rng: np.random.Generator,
    model: RigidSupportMarkerModel,
    params: np.ndarray,
    key: tuple[int, int, int],
    n_frames: int = 300,
    noise_mm: float = 0.5,
    occlusion: float = 0.02,
    gap_frames: int = 15,
    smooth_frames: int = 1,
) -> SynthTrial:
    q = trajectory(rng, n_frames)
    arm = model.predict(q, params)
    # Chest plate moving slowly in the lab.
    t = np.arange(n_frames) / 100.0
    yaw = 0.15 * np.sin(0.7 * t + rng.uniform(0, 6))
    pitch = 0.08 * np.sin(0.5 * t + rng.uniform(0, 6))
    R = axis_rotation(2, yaw) @ axis_rotation(0, pitch)
    o = np.array([1000.0, 500.0, 1200.0]) + 20.0 * np.sin(t)[:, None] * np.array([1.0, 0.5, 0.2])
    arm_lab = np.einsum("nij,nmj->nmi", R, arm) + o[:, None]
    chest_lab = np.einsum("nij,mj->nmi", R, CHEST_LAYOUT_MM) + o[:, None]
    arm_noisy = arm_lab + rng.normal(0.0, noise_mm, arm_lab.shape)
    chest_noisy = chest_lab + rng.normal(0.0, noise_mm, chest_lab.shape)
    # Occlusion: gaps of gap_frames on random markers covering about `occlusion` of the samples.
    n_gaps = int(round(occlusion * n_frames * 16 / gap_frames))
    for _ in range(n_gaps):
        mk = rng.integers(16)
        a = rng.integers(0, n_frames - gap_frames)
        arm_noisy[a:a + gap_frames, mk] = np.nan
    from pipeline.core.markers.chest import arm_in_chest_frame

    arm_chest, _ = arm_in_chest_frame(arm_noisy, chest_noisy, smooth_frames=smooth_frames)
    return SynthTrial(*key, t, q, arm_noisy, chest_noisy, arm_chest)
