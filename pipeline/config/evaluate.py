"""Options of the evaluate stage: planned motions against held-out human motion (beyond the paper)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from pipeline.config.checks import require


class SegmentMode(StrEnum):
    """Which part of a trial is the human target (:mod:`pipeline.stages.evaluate.segments`)."""

    first_stop = "first_stop"  # motion onset to the first stop: the trial's first point-to-point movement
    whole = "whole"  # the whole trial


# Built with the functional API: ``global`` is a Python keyword, and OmegaConf matches a value to a member's name.
BasisChoice = StrEnum("BasisChoice", [("per_task", "per_task"), ("global", "global"), ("both", "both")],
                      module=__name__)
BasisChoice.__doc__ = """Which training trials a learned method (fPC bases and priors, ProMP) learns from:
``per_task`` (the held-out trial's task; its task class, then all tasks, where a task has too few),
``global`` (every task, one model: the paper's single basis) or ``both`` side by side."""


#: ``method`` of the human segment's own rows and motions.
HUMAN = "human"


class MethodKind(StrEnum):
    """What a method of the evaluation is (:data:`METHOD_KINDS`)."""

    baseline = "baseline"  # a planner that learns nothing (per-joint interpolation)
    learned = "learned"  # a planner that learns from the training subjects: one variant per training grouping
    reference = "reference"  # a human floor, not a planner: human segments made to meet the scored start and goal


#: Every method's kind, in the order the report lists them. A new method is one entry here and one
#: producer in :data:`pipeline.stages.evaluate.protocol.PRODUCERS`.
METHOD_KINDS: dict[str, MethodKind] = {
    "fpca_closed_form": MethodKind.learned, "fpca_map": MethodKind.learned,
    "fpca_map_personal": MethodKind.learned, "min_jerk": MethodKind.baseline,
    "linear": MethodKind.baseline, "promp": MethodKind.learned, "dmp": MethodKind.learned,
    "human_repeat": MethodKind.reference, "human_others": MethodKind.reference,
}
#: The methods' stable names, in the order the report lists them.
METHODS = tuple(METHOD_KINDS)
#: Methods that learn from the training subjects (each has a per_task and a global variant).
LEARNED = tuple(m for m, k in METHOD_KINDS.items() if k == MethodKind.learned)
#: Human floors: scored like the methods, but not planners (their rows say ``reference``).
REFERENCES = tuple(m for m, k in METHOD_KINDS.items() if k == MethodKind.reference)


@dataclass
class SegmentConfig:
    """The rule that cuts a trial's first point-to-point movement (fractions of the peak joint-speed norm)."""

    peak_frac: float = 0.3  # the movement: the first speed peak reaching this share of the trial's peak speed
    onset_frac: float = 0.05  # onset: the rise into that peak crosses this share of the peak speed
    stop_frac: float = 0.05  # a stop: the speed stays below this share ...
    min_hold_s: float = 0.1  # ... for at least this long
    dip_prominence: float = 0.2  # or a speed valley at least this deep (blended sub-movements)
    min_duration_s: float = 0.2  # shorter segments are rejected
    lowpass_hz: float = 6.0  # the speed that finds the bounds is taken of the angles low-passed here (0: unfiltered)

    def __post_init__(self) -> None:
        for name in ("onset_frac", "stop_frac"):
            value = getattr(self, name)
            require(0.0 < value < 1.0, f"evaluate.segments.{name}", value, "must lie in (0, 1)")
        require(0.0 < self.peak_frac <= 1.0, "evaluate.segments.peak_frac", self.peak_frac, "must lie in (0, 1]")
        require(self.min_hold_s >= 0, "evaluate.segments.min_hold_s", self.min_hold_s, "must be >= 0")
        require(self.dip_prominence > 0, "evaluate.segments.dip_prominence", self.dip_prominence, "must be > 0")
        require(self.min_duration_s > 0, "evaluate.segments.min_duration_s", self.min_duration_s, "must be > 0")
        require(self.lowpass_hz >= 0, "evaluate.segments.lowpass_hz", self.lowpass_hz, "must be >= 0 (0: unfiltered)")


class PrompCovariance(StrEnum):
    """The ProMP's weight covariance (:class:`pipeline.stages.evaluate.methods.ProMPMethod`)."""

    per_joint = "per_joint"  # joints independent, each its sample covariance (the independent-DoF ProMP)
    full = "full"  # across joints, Ledoit-Wolf shrunk


@dataclass
class PrompConfig:
    """The ProMP baseline (:class:`pipeline.stages.evaluate.methods.ProMPMethod`)."""

    n_weights_per_dim: int = 10  # radial basis functions per joint
    n_steps: int = 100  # common length the training segments are resampled to
    noise_std_rad: float = 1.0e-4  # std of the start/goal observations it is conditioned on (rad)
    weight_ridge: float = 1.0e-8  # added to the diagonal of the weight covariance
    covariance: PrompCovariance = PrompCovariance.per_joint  # per_joint | full

    def __post_init__(self) -> None:
        require(self.n_weights_per_dim >= 2, "evaluate.promp.n_weights_per_dim", self.n_weights_per_dim, "must be >= 2")
        require(self.n_steps >= self.n_weights_per_dim, "evaluate.promp.n_steps", self.n_steps,
                f"must be >= evaluate.promp.n_weights_per_dim={self.n_weights_per_dim}")
        require(self.noise_std_rad > 0, "evaluate.promp.noise_std_rad", self.noise_std_rad, "must be > 0")
        require(self.weight_ridge >= 0, "evaluate.promp.weight_ridge", self.weight_ridge, "must be >= 0")


@dataclass
class DmpConfig:
    """The DMP baseline (:class:`pipeline.stages.evaluate.methods.DMPMethod`)."""

    n_weights_per_dim: int = 10  # radial basis functions of the forcing term per joint
    alpha_y: float = 25.0  # spring-damper gain of the transformation system (beta_y = alpha_y / 4: critically damped)
    smooth_scaling: bool = False  # Pastor et al. 2009's goal-change term (movement_primitives' smooth_scaling)
    regularization: float = 0.0  # ridge coefficient of the forcing term's regression

    def __post_init__(self) -> None:
        require(self.n_weights_per_dim >= 2, "evaluate.dmp.n_weights_per_dim", self.n_weights_per_dim, "must be >= 2")
        require(self.alpha_y > 0, "evaluate.dmp.alpha_y", self.alpha_y, "must be > 0")
        require(self.regularization >= 0, "evaluate.dmp.regularization", self.regularization, "must be >= 0")


@dataclass
class SelectionRecord:
    """How one setting was chosen (written by ``tools/select_evaluate.py``, repeated in the report)."""

    setting: str = ""  # the key(s), e.g. evaluate.n_components
    candidates: str = ""  # the values tried, each with its figure: "2 (4.10), 3 (3.95)"
    chosen: str = ""  # the value frozen in the config
    criterion: str = ""  # what was minimised, on which data


@dataclass
class EvaluateConfig:
    """How planned motions are compared with held-out human motion.

    See :mod:`pipeline.stages.evaluate.protocol`. The fPC methods use the
    fpca stage's options (``fpca.representation``, ``smoothing``,
    ``n_basis``) for their per-fold bases and the plan stage's basis window
    and time map (``plan.basis_window``, ``plan.time_warp``).
    """

    # k >= 2: k folds of whole subjects (leave one out with k or fewer subjects) | 0: leave one subject out
    folds: int = 5
    segment: SegmentMode = SegmentMode.first_stop  # first_stop: onset to the first stop | whole: the whole trial
    segments: SegmentConfig = field(default_factory=SegmentConfig)
    # any of fpca_closed_form, fpca_map, fpca_map_personal, min_jerk, linear, promp, dmp (planners),
    # human_repeat, human_others (floors)
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    basis: BasisChoice = BasisChoice["both"]  # per_task (the primary variant) | global (the paper's) | both
    n_components: int = 4  # s_max of the per-fold bases (a group of n training segments gets at most n - 1)
    # fpca_map's prior: null = the Ledoit-Wolf estimate of the correlation's shrinkage, or a fixed value in [0, 1]
    shrinkage: float | None = None
    # fpca_map_personal: how many of the held-out person's other repetitions of the task tune the prior (one row each)
    personal_k: list[int] = field(default_factory=lambda: [1, 2, 4])
    # fpca_map_personal's between- and within-person covariances, shrunk towards their diagonals: null = the
    # Ledoit-Wolf estimate of each, or a fixed value in [0, 1] (its own setting: a person's offset is another
    # estimate than the population's spread)
    personal_shrinkage: float | None = None
    # fpca_map_personal: the factor on the between-person covariance after its shrinkage (1: the moment estimate;
    # > 1 leaves a person's offset more room than the few training people's plug-in estimate gives it)
    personal_between_scale: float = 1.0
    min_group_trials: int = 10  # a task with fewer training segments learns from its task class (then from all tasks)
    n_samples: int = 100  # points of the normalised-time grid the training segments are resampled to
    promp: PrompConfig = field(default_factory=PrompConfig)
    dmp: DmpConfig = field(default_factory=DmpConfig)
    figure_trials: int = 4  # trials drawn in the figure of human against methods
    max_trajectory_trials: int = 0  # trials whose sampled motions go to trajectories.parquet (0: every trial)
    # how the settings above were chosen (a dataset's config records it; the report repeats it)
    selection: list[SelectionRecord] = field(default_factory=list)
    selection_note: str = ""  # one paragraph above that table: the data and command of the selection

    def __post_init__(self) -> None:
        require(self.folds == 0 or self.folds >= 2, "evaluate.folds", self.folds,
                "must be 0 (leave one subject out) or at least 2")
        unknown = [m for m in self.methods if m not in METHODS]
        require(not unknown, "evaluate.methods", list(self.methods),
                f"names unknown method(s) {unknown}; the methods are " + ", ".join(METHODS))
        require(len(self.methods) > 0 and len(set(self.methods)) == len(self.methods), "evaluate.methods",
                list(self.methods), "must list each method once, at least one")
        require(self.n_components >= 1, "evaluate.n_components", self.n_components, "must be >= 1")
        require(self.shrinkage is None or 0.0 <= self.shrinkage <= 1.0, "evaluate.shrinkage", self.shrinkage,
                "must be null (Ledoit-Wolf) or lie in [0, 1]")
        require(self.personal_shrinkage is None or 0.0 <= self.personal_shrinkage <= 1.0,
                "evaluate.personal_shrinkage", self.personal_shrinkage, "must be null (Ledoit-Wolf) or lie in [0, 1]")
        require(math.isfinite(self.personal_between_scale) and self.personal_between_scale >= 0.0,
                "evaluate.personal_between_scale", self.personal_between_scale, "must be a finite number >= 0")
        require(len(self.personal_k) > 0 and all(int(k) >= 1 for k in self.personal_k)
                and len(set(self.personal_k)) == len(self.personal_k), "evaluate.personal_k", list(self.personal_k),
                "must list distinct repetition counts >= 1, at least one")
        require(self.min_group_trials >= 2, "evaluate.min_group_trials", self.min_group_trials, "must be >= 2")
        require(self.n_samples >= 10, "evaluate.n_samples", self.n_samples, "must be >= 10")
        require(self.figure_trials >= 0, "evaluate.figure_trials", self.figure_trials, "must be >= 0")
        require(self.max_trajectory_trials >= 0, "evaluate.max_trajectory_trials", self.max_trajectory_trials,
                "must be >= 0")

    def bases(self) -> tuple[str, ...]:
        """The training groupings the learned methods run with, primary first."""
        if self.basis == "both":
            return ("per_task", "global")
        return (str(self.basis),)
