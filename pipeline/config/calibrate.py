"""Options of the calibrate stage (paper eq. 1-2) and of the chest-plate reference frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass
class ChestFrameConfig:
    """The chest-plate reference frame (shared by calibrate and identify)."""

    outlier_mm: float = 10.0  # a chest marker this far from the fitted plate is dropped (ghost / swap)
    smooth_frames: int = 11  # average the chest markers over this many frames before the fit (1: off; odd)
    max_gap_frames: int = 50  # frames without a plate fit in runs up to this long get an interpolated pose (0: off)


@dataclass
class CalibrateConfig:
    """Per-subject bounded least squares over p_G and the poses of N_p frames."""

    n_frames: int = 10  # N_p: calibration frames per subject, equally spaced over its trials (paper: 10)
    initial_params: Optional[list[float]] = None  # first estimate p_0, 14 values in PARAM_NAMES order (null: nominal)
    # D_p: maximum deviation from p_0, per kind of parameter.
    deviation_length_mm: float = 60.0  # bone lengths l_ua, l_fa
    deviation_shoulder_mm: float = 50.0  # shoulder offset t_x, t_y, t_z
    deviation_along_mm: float = 40.0  # support position along its segment
    deviation_angle_rad: float = 0.6  # support rotation about its segment
    deviation_radial_mm: float = 20.0  # support distance from the segment axis
    loss: str = "soft_l1"  # linear (eq. 1 as written) | soft_l1 | huber | cauchy | arctan (robust to ghosts)
    f_scale_mm: float = 2.0  # residual scale of the robust loss
    max_nfev: int = 200  # residual evaluations per attempt
    max_residual_mm: float = 3.0  # RMS marker residual (inliers) above which a fit counts as not converged
    outlier_mm: float = 15.0  # marker samples this far from the fit are outliers: counted, left out of the RMS
    n_restarts: int = 3  # extra attempts from perturbed p_0 when a fit does not converge (seeded by `seed`)
    chest: ChestFrameConfig = field(default_factory=ChestFrameConfig)
