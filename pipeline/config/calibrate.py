"""Options of the calibrate stage (paper eq. 1-2)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pipeline.config.checks import require

N_PARAMS = 14  # the paper's p_G (pipeline.core.markers.models.PARAM_NAMES)


class Loss(StrEnum):
    """Loss of the calibration's least squares (scipy ``least_squares`` names)."""

    linear = "linear"  # eq. 1 as written
    soft_l1 = "soft_l1"
    huber = "huber"
    cauchy = "cauchy"
    arctan = "arctan"


@dataclass
class CalibrateConfig:
    """Per-subject bounded least squares over p_G and the poses of N_p frames."""

    n_frames: int = 10  # N_p: calibration frames per subject, equally spaced over its trials (paper: 10)
    initial_params: list[float] | None = None  # first estimate p_0, 14 values in PARAM_NAMES order (null: nominal)
    # D_p: maximum deviation from p_0, per kind of parameter.
    deviation_length_mm: float = 60.0  # bone lengths l_ua, l_fa
    deviation_shoulder_mm: float = 50.0  # shoulder offset t_x, t_y, t_z
    deviation_along_mm: float = 40.0  # support position along its segment
    deviation_angle_rad: float = 0.6  # support rotation about its segment
    deviation_radial_mm: float = 20.0  # support distance from the segment axis
    loss: Loss = Loss.soft_l1  # linear (eq. 1 as written) | soft_l1 | huber | cauchy | arctan (robust to ghosts)
    f_scale_mm: float = 2.0  # residual scale of the robust loss
    max_nfev: int = 200  # residual evaluations per attempt
    max_residual_mm: float = 3.0  # RMS marker residual (inliers) above which a fit counts as not converged
    outlier_mm: float = 15.0  # marker samples this far from the fit are outliers: counted, left out of the RMS
    max_outlier_fraction: float = 0.1  # share of outlier samples above which a fit is rejected
    swap_tolerance_mm: float = 10.0  # cluster distances off their layout by more than this: a suspect label swap
    n_restarts: int = 3  # extra attempts from perturbed p_0 when a fit does not converge (seeded by `seed`)

    def __post_init__(self) -> None:
        require(self.n_frames >= 2, "calibrate.n_frames", self.n_frames, "must be at least 2 (N_p)")
        if self.initial_params is not None:
            require(len(self.initial_params) == N_PARAMS, "calibrate.initial_params", self.initial_params,
                    f"must list {N_PARAMS} values in PARAM_NAMES order")
        for name in ("deviation_length_mm", "deviation_shoulder_mm", "deviation_along_mm", "deviation_angle_rad",
                     "deviation_radial_mm", "f_scale_mm", "max_residual_mm", "outlier_mm"):
            require(getattr(self, name) > 0, f"calibrate.{name}", getattr(self, name), "must be > 0")
        require(0 <= self.max_outlier_fraction < 1, "calibrate.max_outlier_fraction", self.max_outlier_fraction,
                "must be in [0, 1)")
        require(self.swap_tolerance_mm > 0, "calibrate.swap_tolerance_mm", self.swap_tolerance_mm, "must be > 0")
        require(self.max_nfev >= 1, "calibrate.max_nfev", self.max_nfev, "must be >= 1")
        require(self.n_restarts >= 0, "calibrate.n_restarts", self.n_restarts, "must be >= 0")

    @staticmethod
    def deviation_keys() -> list[str]:
        """The key of each parameter's D_p half-width, in PARAM_NAMES order (the key to widen at a bound)."""
        kinds = ["calibrate.deviation_length_mm"] * 2 + ["calibrate.deviation_shoulder_mm"] * 3
        return kinds + ["calibrate.deviation_along_mm", "calibrate.deviation_angle_rad",
                        "calibrate.deviation_radial_mm"] * 3

    def deviations(self) -> list[float]:
        """D_p half-widths in PARAM_NAMES order (lengths, shoulder, then along/angle/radial per support)."""
        return [float(getattr(self, key.removeprefix("calibrate."))) for key in self.deviation_keys()]
