"""Options of the normalize stage (time normalisation, paper eq. 4)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pipeline.config.checks import require


class Method(StrEnum):
    """How a trial is aligned to its reference (:mod:`pipeline.stages.normalize.time_warping`)."""

    affine = "affine"  # eq. 4: stretch + shift
    dtw = "dtw"  # multivariate dynamic time warping (dtaidistance)
    elastic = "elastic"  # Fisher-Rao elastic registration (scikit-fda)


# Built with the functional API: ``global`` is a Python keyword, and OmegaConf
# matches a value to a member's name.
Reference = StrEnum("Reference", [("per_task", "per_task"), ("global", "global")], module=__name__)
Reference.__doc__ = """Which trials share a reference: ``per_task`` (one per task) or ``global`` (one for the
whole dataset)."""


class InitialWarp(StrEnum):
    """Where eq. 4's fit starts and what its stretch bounds are relative to.

    See :func:`pipeline.stages.normalize.time_warping.fit_affine_warps`.
    """

    # the affine map of the trial's movement span onto the reference's (rest of any length allowed)
    movement = "movement"
    duration = "duration"  # the ratio of the recordings' durations (whole trial onto whole reference)


@dataclass
class NormalizeConfig:
    """How every trial is brought onto the common normalised-time grid.

    See :mod:`pipeline.stages.normalize.time_warping` for the methods and how the reference
    trajectory is chosen.
    """

    # affine (eq. 4: stretch + shift) | dtw (dtaidistance) | elastic (scikit-fda Fisher-Rao)
    method: Method = Method.affine
    n_samples: int = 100  # points of the common grid over normalised time [0, 1]
    reference: Reference = Reference.per_task  # per_task: one reference per task | global: one for the whole dataset
    # times the reference is replaced by the mean of the aligned trials and re-fitted (each pass costs one more fit)
    reference_iterations: int = 0
    remove_offset: bool = True  # eq. 4 up to a constant per-joint offset (timing, not posture); false: literal eq. 4
    n_fit: int = 100  # reference times at which eq. 4's norm is evaluated
    # movement: start from (and bound S around) the movement-span map | duration: the duration ratio
    initial_warp: InitialWarp = InitialWarp.movement
    # movement span: where the cumulative squared joint speed passes this fraction and 1 - it
    movement_quantile: float = 0.02
    # S stays within [r/ratio, r*ratio], r the initial warp's stretch (movement spans or durations)
    max_stretch_ratio: float = 2.0
    max_extrapolated_fraction: float = 0.25  # reject a warp mapping more of the reference window outside the trial
    min_coverage: float = 0.5  # reject a warp covering less of the trial's own span than this
    # reject a trial whose eq. 4 RMS residual exceeds this times the reference's RMS excursion about its mean
    max_shape_residual: float = 1.0
    min_frames: int = 20  # trials with fewer usable frames are rejected (too short to warp)
    # NaN runs (and identify `ok`=false frames) up to this length are interpolated (trimmed at the ends);
    # longer: rejected
    max_gap_frames: int = 10
    flat_tol_rad: float = 1.0e-3  # a trial (or reference) in which no joint moves this much is flat: rejected
    dtw_window_fraction: float | None = None  # dtw only: Sakoe-Chiba band as a fraction of the longer trial
    elastic_penalty: float = 0.0  # elastic only: scikit-fda's warping penalty (0: free warping)

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, what: str) -> None:
            require(ok, f"normalize.{name}", getattr(self, name), what)

        check("n_samples", self.n_samples >= 5, "must be at least 5")
        check("reference_iterations", self.reference_iterations >= 0, "must be >= 0")
        check("n_fit", self.n_fit >= 10, "must be at least 10")
        check("max_stretch_ratio", self.max_stretch_ratio > 1.0, "must be > 1")
        check("movement_quantile", 0.0 < self.movement_quantile < 0.5, "must be in (0, 0.5)")
        check("max_shape_residual", self.max_shape_residual > 0.0, "must be > 0")
        check("max_extrapolated_fraction", 0.0 <= self.max_extrapolated_fraction < 1.0, "must be in [0, 1)")
        check("min_coverage", 0.0 <= self.min_coverage <= 1.0, "must be in [0, 1]")
        check("min_frames", self.min_frames >= 3, "must be at least 3")
        check("max_gap_frames", self.max_gap_frames >= 0, "must be >= 0")
        check("flat_tol_rad", self.flat_tol_rad > 0.0, "must be > 0")
        check("elastic_penalty", self.elastic_penalty >= 0.0, "must be >= 0")
        if self.dtw_window_fraction is not None:
            check("dtw_window_fraction", 0.0 < self.dtw_window_fraction <= 1.0, "must be in (0, 1]")
