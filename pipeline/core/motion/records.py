"""The records the stages exchange: pure data (arrays with shapes and units), no file format.

Their on-disk forms are the contracts in :mod:`pipeline.core.artifacts`; math
modules build and read these records without importing any I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray

_NAN = math.nan


@dataclass(frozen=True)
class FunctionalBasis:
    """Per-joint mean trajectory and functional principal components on a grid.

    Attributes
    ----------
    t_norm : array, shape (n_samples,)
        Normalised time grid on [0, 1].
    mean_rad : array, shape (7, n_samples)
        ``S_0``: the mean of the centred trajectories, per joint.
    components : array, shape (7, s_max, n_samples)
        ``S_1..S_smax`` per joint, unit L2 norm on [0, 1], mutually orthogonal.
    explained_variance_ratio : array, shape (7, s_max)
    """

    t_norm: FloatArray
    mean_rad: FloatArray
    components: FloatArray
    explained_variance_ratio: FloatArray

    def __post_init__(self) -> None:
        n = self.t_norm.shape[0]
        if self.mean_rad.shape != (N_JOINTS, n):
            raise ValueError(f"mean_rad must have shape (7, {n}), got {self.mean_rad.shape}")
        if self.components.ndim != 3 or self.components.shape[0] != N_JOINTS or self.components.shape[2] != n:
            raise ValueError(f"components must have shape (7, s_max, {n}), got {self.components.shape}")
        if self.explained_variance_ratio.shape != self.components.shape[:2]:
            raise ValueError("explained_variance_ratio must have shape (7, s_max)")
        for name in ("t_norm", "mean_rad", "components", "explained_variance_ratio"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"basis {name} has non-finite values")

    @property
    def n_components(self) -> int:
        """``s_max``: components per joint."""
        return int(self.components.shape[1])


@dataclass(frozen=True)
class TrialScores:
    """Eq. 5-6 of every trial of a selection, per joint.

    Attributes
    ----------
    keys : list of TrialKey, length n_trials
    q_bar : array, shape (n_trials, 7)
        Eq. 6: each trial's time-averaged posture (rad).
    alpha : array, shape (n_trials, 7, s_max)
        Eq. 5's weights of ``S_1..S_smax`` (rad sqrt(normalised time)).
    """

    keys: list[TrialKey]
    q_bar: FloatArray
    alpha: FloatArray

    def __post_init__(self) -> None:
        n = len(self.keys)
        if self.q_bar.shape != (n, N_JOINTS):
            raise ValueError(f"q_bar must have shape ({n}, 7), got {self.q_bar.shape}")
        if self.alpha.ndim != 3 or self.alpha.shape[:2] != (n, N_JOINTS):
            raise ValueError(f"alpha must have shape ({n}, 7, s_max), got {self.alpha.shape}")


@dataclass(frozen=True, kw_only=True)
class PlanResult:
    """One row of ``results.parquet``: a scenario and variant.

    Units and meaning of the fields: :data:`pipeline.core.artifacts.plan.RESULTS_SCHEMA`.

    The figures of a motion that was not planned (a row that failed before
    or during planning) keep their defaults: NaN, empty lists, ``False``, 0.
    """

    task: str
    n_obstacles: int
    placement: str
    variant: str
    status: str
    message: str
    success: bool = False
    M: int = 0
    start_error_rad: float = _NAN
    goal_error_rad: float = _NAN
    obstacles: list[list[float]] = field(default_factory=list)
    obstacles_table: list[list[float]] = field(default_factory=list)
    min_distance_mm: list[float] = field(default_factory=list)
    min_distance_free_mm: list[float] = field(default_factory=list)
    cleared: bool = False
    free_hits: bool = False
    within_joint_limits: bool = False
    cost_by_M: list[float] = field(default_factory=list)
    cost_M0: float = _NAN
    first_component_share: float = _NAN
    stop_reason: str = ""
    runtime_s: float = _NAN
    n_evaluations: int = 0
    cost_global: float = _NAN
    runtime_global_s: float = _NAN
    fallback_joints: list[int] = field(default_factory=list)
    closed_form_exact: bool = False
    duration_s: float
    basis_window: list[float]
    time_warp: str
    jerk_norm_rad: float = _NAN
    jerk_integral_rad2_s5: float = _NAN
    dimensionless_jerk: float = _NAN
    log_dimensionless_jerk: float = _NAN
    sparc: float = _NAN
    speed_peaks: list[int] = field(default_factory=list)
    min_jerk_r2: list[float] = field(default_factory=list)
    speed_min_jerk_r2: float = _NAN
    start_speed_rad_s: float = _NAN
    end_speed_rad_s: float = _NAN
    peak_speed_rad_s: float = _NAN
    min_duration_s: float = _NAN

    @property
    def key(self) -> tuple[str, int, str, str]:
        """``(task, n_obstacles, placement, variant)``."""
        return (self.task, self.n_obstacles, self.placement, self.variant)
