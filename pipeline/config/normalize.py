"""Options of the normalize stage (time normalisation, paper eq. 4)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass
class NormalizeConfig:
    """How every trial is brought onto the common normalised-time grid.

    See :mod:`pipeline.stages.normalize.time_warping` for the methods and how the reference
    trajectory is chosen.
    """

    method: str = "affine"  # affine (eq. 4: stretch + shift) | dtw (dtaidistance) | elastic (scikit-fda Fisher-Rao)
    n_samples: int = 100  # points of the common grid over normalised time [0, 1]
    reference: str = "per_task"  # per_task: one reference per task | global: one for the whole dataset
    reference_iterations: int = 0  # times the reference is replaced by the mean of the aligned trials and re-fitted (each pass costs one more fit)
    remove_offset: bool = True  # eq. 4 up to a constant per-joint offset (timing, not posture); false: literal eq. 4
    n_fit: int = 100  # reference times at which eq. 4's norm is evaluated
    max_stretch_ratio: float = 2.0  # S stays within [r/ratio, r*ratio], r = trial duration / reference duration
    max_extrapolated_fraction: float = 0.25  # reject a warp mapping more of the reference window outside the trial
    min_coverage: float = 0.5  # reject a warp covering less of the trial's own span than this
    min_frames: int = 20  # trials with fewer usable frames are rejected (too short to warp)
    max_gap_frames: int = 10  # NaN runs (and identify `ok`=false frames) up to this length are interpolated (trimmed at the ends); longer: rejected
    flat_tol_rad: float = 1.0e-3  # a trial (or reference) in which no joint moves this much is flat: rejected
    dtw_window_fraction: Optional[float] = None  # dtw only: Sakoe-Chiba band as a fraction of the longer trial
    elastic_penalty: float = 0.0  # elastic only: scikit-fda's warping penalty (0: free warping)
