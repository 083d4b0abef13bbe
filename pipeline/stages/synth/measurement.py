"""What the cameras see: trunk motion in the lab, noise, occlusion gaps."""

from __future__ import annotations

from typing import cast

import numpy as np

from pipeline.config.synth import OcclusionConfig, TrunkConfig
from pipeline.core.arm.chain import axis_rotation
from pipeline.core.vocabulary.types import FloatArray


def subject_placement(rng: np.random.Generator, cfg: TrunkConfig) -> tuple[float, FloatArray]:
    """A subject's heading (rad, about the lab's vertical) and chest position (mm)."""
    heading = np.deg2rad(rng.uniform(*cast("tuple[float, float]", cfg.heading_range_deg)))  # [low, high]
    origin = np.array([rng.normal(0.0, 50.0), rng.normal(0.0, 50.0), cfg.chest_height_mm])
    return float(heading), origin


def chest_trajectory(
    time_s: FloatArray, heading_rad: float, origin_mm: FloatArray, rng: np.random.Generator, cfg: TrunkConfig
) -> tuple[FloatArray, FloatArray]:
    """Pose of the chest plate in the lab over a trial: slow sway and turn.

    Each of the 3 translations and 3 rotations is a sum of two sinusoids of
    random frequency in ``cfg.sway_freq_hz`` and phase.

    Returns
    -------
    R : array, shape (n, 3, 3)
        Chest-to-lab rotations.
    o_mm : array, shape (n, 3)
        Chest-plate origin in the lab.
    """
    t = np.asarray(time_s, dtype=float)[:, None]
    freq = rng.uniform(*cast("tuple[float, float]", cfg.sway_freq_hz), size=(2, 6))  # [low, high]
    phase = rng.uniform(0.0, 2 * np.pi, size=(2, 6))
    amp = rng.uniform(0.3, 1.0, size=(2, 6)) / 2.0
    wave = (amp[0] * np.sin(2 * np.pi * freq[0] * t + phase[0]) + amp[1] * np.sin(2 * np.pi * freq[1] * t + phase[1]))
    translation = cfg.sway_mm * wave[:, :3]
    angles = np.deg2rad(cfg.sway_deg) * wave[:, 3:]
    R = axis_rotation(2, heading_rad + angles[:, 0]) @ axis_rotation(0, angles[:, 1]) @ axis_rotation(1, angles[:, 2])
    return R, origin_mm + translation


def to_lab(points_mm: FloatArray, R: FloatArray, o_mm: FloatArray) -> FloatArray:
    """Chest-frame points (n, m, 3) to the lab frame: ``R x + o`` per frame."""
    return np.einsum("nij,nmj->nmi", R, points_mm) + o_mm[:, None, :]


def occlusion_mask(
    n_frames: int, rates_per_s: FloatArray, rate_hz: float, rng: np.random.Generator, cfg: OcclusionConfig,
    support_slices: list[slice] | None = None,
) -> np.ndarray:
    """Which samples are hidden: runs of missing frames per marker.

    Parameters
    ----------
    n_frames : int
    rates_per_s : array, shape (n_markers,)
        Gap starts per second, per marker.
    support_slices : list of slice, optional
        Marker groups that can drop out together (``cfg.support_gap_rate_per_s``).

    Returns
    -------
    mask : bool array, shape (n_frames, n_markers)
        True where the sample is missing.
    """
    n_markers = len(rates_per_s)
    mask = np.zeros((n_frames, n_markers), dtype=bool)
    duration = n_frames / rate_hz
    mean_len = max(cfg.mean_gap_s * rate_hz, 1.0)
    max_len = max(int(round(cfg.max_gap_s * rate_hz)), 1)

    def gaps(rate: float) -> list[tuple[int, int]]:
        k = rng.poisson(rate * duration)
        starts = rng.integers(0, n_frames, size=k)
        lengths = np.minimum(rng.geometric(1.0 / mean_len, size=k), max_len)
        return list(zip(starts.tolist(), (starts + lengths).tolist(), strict=True))

    for m in range(n_markers):
        for a, b in gaps(float(rates_per_s[m])):
            mask[a:b, m] = True
    if support_slices and cfg.support_gap_rate_per_s > 0:
        for sl in support_slices:
            for a, b in gaps(cfg.support_gap_rate_per_s):
                mask[a:b, sl] = True
    return mask
