"""Options of the plan stage (pipeline/stages/plan/): scenarios, cost (17), Algorithm 1.

Every default and every valid value of the planner lives here. Named
choices are :class:`enum.StrEnum` fields (OmegaConf rejects other values
while composing, naming the key). ``task`` and ``obstacles`` select one value
or ``all`` and are checked in ``__post_init__`` (the error shows the key and
the value given, e.g. ``plan.task='T9'``), and so is ``basis_window``, which is
a named choice or an ``"a,b"`` pair that an enum cannot express.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TypeVar

from pipeline.config.checks import require


class Task(StrEnum):
    """The paper's tasks (Table 1)."""

    T1 = "T1"
    T2 = "T2"
    T3 = "T3"
    T4 = "T4"


#: Obstacle counts of the paper's scenarios (Table 2).
OBSTACLE_COUNTS = (0, 1, 2)

#: What ``plan.task`` and ``plan.obstacles`` take besides one value: every value, in order.
ALL = "all"


class Placement(StrEnum):
    """Where the obstacles are put (see :mod:`pipeline.stages.plan.scenarios`)."""

    paper = "paper"  # Table 2's centres as given
    on_free_path = "on_free_path"  # moved onto the free-motion arm path (the paper's protocol)
    all = "all"  # both, in this order


class Variant(StrEnum):
    """How start and goal enter cost (17) (see :mod:`pipeline.stages.plan.optimize`)."""

    penalty = "penalty"  # eq. (17) as printed: start and goal are soft
    exact = "exact"  # start and goal as equality constraints
    all = "all"  # both, in this order


class BasisWindow(StrEnum):
    """Named windows of the basis time (``plan.basis_window`` also takes ``"a,b"``)."""

    full = "full"  # the paper: u in [0, 1]
    reach = "reach"  # motion onset to the end of the reach (trajectory.reach_window)
    auto = "auto"  # [0, b], b from trajectory.auto_window_end


class TimeWarp(StrEnum):
    """How the motion's time maps onto its basis window (see :mod:`pipeline.core.motion.trajectory`)."""

    auto = "auto"  # minjerk on a cropped window, linear on [0, 1]
    linear = "linear"  # the paper
    minjerk = "minjerk"  # minimum-jerk time scaling: start and end at rest


class Potential(StrEnum):
    """Form of the obstacle potential (see :mod:`pipeline.stages.plan.obstacles`)."""

    penetration = "penetration"  # pushes out of a penetrated sphere
    literal = "literal"  # eq. (19) as printed


#: The local optimiser (scipy names; ``trust-constr`` is not an identifier, hence the functional form).
Method = StrEnum("Method", [("slsqp", "slsqp"), ("trust-constr", "trust-constr")])
Method.__doc__ = "The local optimiser: ``slsqp`` or ``trust-constr`` (scipy's interior-point-like trust-region SQP)."


class GlobalSearch(StrEnum):
    """Restarts around the local optimum at the enrolled M (beyond the paper)."""

    none = "none"
    multistart = "multistart"  # always
    on_failure = "on_failure"  # only when the local solve leaves an obstacle hit


def parse_basis_window(value: str) -> BasisWindow | tuple[float, float] | None:
    """``plan.basis_window`` as a named window or ``(a, b)``; None when it is neither.

    ``"a,b"`` (brackets allowed) needs ``0 <= a < b <= 1``; names are matched
    without regard to case or surrounding blanks.
    """
    text = str(value).strip().lower()
    if text in BasisWindow.__members__:
        return BasisWindow(text)
    try:
        a, b = (float(v) for v in text.strip("[]()").split(","))
    except ValueError:
        return None
    return (a, b) if 0.0 <= a < b <= 1.0 else None


def _selected_task(value: str) -> Task | None:
    try:
        return Task(str(value).upper().replace(".", ""))
    except ValueError:
        return None


def _selected_count(value: str) -> int | None:
    try:
        n = int(value)
    except (TypeError, ValueError):
        return None
    return n if n in OBSTACLE_COUNTS else None


_T = TypeVar("_T")


def _all_or_one(value: str, every: list[_T], parse: Callable[[str], _T | None]) -> list[_T]:
    """``every`` for ``all``, else the one choice ``value`` names (``PlanConfig.__post_init__`` checked it parses)."""
    if value == ALL:
        return every
    one = parse(value)
    assert one is not None
    return [one]


@dataclass
class PlanConfig:
    """Options of the plan stage; the scenario data (paper Tables 1-2) come from conf/plan/."""

    # -- which scenarios ------------------------------------------------------------------
    task: str = ALL  # T1 | T2 | T3 | T4 | all (comma-free: sweep with -m plan.task=T1,T2)
    obstacles: str = ALL  # 0 | 1 | 2 | all: obstacle count (paper Table 2)
    # paper | on_free_path | all (obstacle centres; see pipeline/stages/plan/scenarios.py)
    placement: Placement = Placement.all
    variant: Variant = Variant.all  # penalty (eq. 17 as printed) | exact (start/goal as equalities) | all
    # -- inputs -----------------------------------------------------------------------------
    basis: str | None = None  # folder with basis.parquet/variance.parquet; default processed/fpca/<tag>
    # full (paper: u in [0, 1]) | reach (motion onset to end of reach, trajectory.reach_window)
    # | auto ([0, b], trajectory.auto_window_end) | "a,b"
    basis_window: str = "reach"
    # auto (minjerk on a cropped window, linear on [0, 1]) | linear (paper) | minjerk (start/end at rest)
    time_warp: TimeWarp = TimeWarp.auto
    # -- model ------------------------------------------------------------------------------
    duration_s: float = 1.5  # t'_fin of every planned motion (s)
    # shoulder in the chest-plate frame (nominal t of the marker model)
    shoulder_mm: list[float] = field(default_factory=lambda: [180.0, -60.0, 110.0])
    upper_arm_mm: float = 300.0  # l_ua of the dummy human (ARM_MODEL.md)
    forearm_mm: float = 260.0  # l_fa of the dummy human
    # -- cost (17) and potential (18-19) ----------------------------------------------------
    rho: float = 0.1  # obstacle weight rho (rad^2 mm^2): cost = endpoint error (rad^2) + rho * sum 1/m_i^2
    # penetration (pushes out of a penetrated sphere) | literal (eq. 19 as printed)
    potential: Potential = Potential.penetration
    penetration_weight: float = 10.0  # kappa of the quadratic penetration penalty (penetration form)
    softmin_mm: float = 2.0  # smooth-minimum temperature of m_i (0: hard minimum)
    weight_reg: float = 1.0e-4  # ridge lambda on the weights of components >= 2 (rad^2); 0 = the paper's cost
    # weight (dimensionless) of the squared goal speed ||dq/du(1)||^2: arrive at rest (beyond the paper;
    # no effect with time_warp minjerk, which arrives at rest)
    rest_weight: float = 0.0
    joint_limits: bool = True  # impose cfg.arm.joint_limits_rad as linear constraints (beyond the paper)
    min_delta: float = 0.01  # |S_k(1) - S_k(0)| below this counts as zero in the closed form
    # -- Algorithm 1 ------------------------------------------------------------------------
    smax: int = 4  # most components enrolled
    R_tol: float = 0.05  # stop when a new component lowers the cost by less than R_tol (relative)
    clearance_mm: float = 5.0  # a solution is "sufficiently far" when every m_i > R_i + clearance
    endpoint_tol_rad: float = 1.0e-3  # ... and start/goal errors are below this
    method: Method = Method.slsqp  # slsqp | trust-constr (scipy interior-point-like trust-region SQP)
    max_iter: int = 200  # iterations per local solve
    tol: float = 1.0e-9  # optimiser tolerance on the scaled cost
    n_eval: int = 100  # trajectory samples on which the potential is evaluated during optimisation
    n_limit: int = 100  # samples on which the joint limits are imposed
    limit_margin_rad: float = 0.005  # joint ranges shrunk by this in the optimisation (motion between samples)
    n_output: int = 200  # samples per trajectory in trajectories.parquet, figures, .rrd, and the dense checks
    # -- beyond the paper -------------------------------------------------------------------
    # none | multistart (always) | on_failure (only when the local solve leaves an obstacle hit):
    # restarts around the local optimum at the enrolled M
    global_search: GlobalSearch = GlobalSearch.on_failure
    global_starts: int = 8  # restarts of the multistart search
    global_sigma: float = 0.5  # std of the perturbation of the weights of components >= 2
    max_joint_speed_rad_s: float = 3.0  # joint speed limit of the time-optimal retiming (results: min_duration_s)
    max_joint_acc_rad_s2: float = 20.0  # joint acceleration limit of the same retiming
    # -- outputs ----------------------------------------------------------------------------
    figures: bool = True  # Fig. 10/11-like PNGs
    # -- scenario data ----------------------------------------------------------------------
    scenarios_file: str = "conf/plan/paper.yaml"  # paper Tables 1 (poses) and 2 (obstacles), relative to paths.root

    def __post_init__(self) -> None:
        choices = f"is not one of {[str(t) for t in Task]} (or all)"
        require(self.task == ALL or _selected_task(self.task) is not None, "plan.task", self.task, choices)
        require(self.obstacles == ALL or _selected_count(self.obstacles) is not None, "plan.obstacles",
                self.obstacles, f"is not one of {list(OBSTACLE_COUNTS)} (or all)")
        require(parse_basis_window(self.basis_window) is not None, "plan.basis_window", self.basis_window,
                "is not full, auto, reach or 'a,b' with 0 <= a < b <= 1")
        for name in ("duration_s", "min_delta", "endpoint_tol_rad", "tol", "max_joint_speed_rad_s",
                     "max_joint_acc_rad_s2", "upper_arm_mm", "forearm_mm"):
            require(getattr(self, name) > 0, f"plan.{name}", getattr(self, name), "must be > 0")
        for name in ("rho", "R_tol", "softmin_mm", "penetration_weight", "weight_reg", "rest_weight", "clearance_mm",
                     "limit_margin_rad", "global_sigma"):
            require(getattr(self, name) >= 0, f"plan.{name}", getattr(self, name), "must be >= 0")
        for name, least in (("smax", 1), ("max_iter", 1), ("global_starts", 1), ("n_eval", 10), ("n_limit", 2),
                            ("n_output", 10)):
            require(getattr(self, name) >= least, f"plan.{name}", getattr(self, name), f"must be >= {least}")
        require(len(self.shoulder_mm) == 3, "plan.shoulder_mm", self.shoulder_mm, "must hold 3 coordinates (mm)")

    # -- the selection ----------------------------------------------------------------------
    def tasks(self) -> list[Task]:
        """The tasks selected by ``plan.task``, in Table 1's order."""
        return _all_or_one(self.task, list(Task), _selected_task)

    def obstacle_counts(self) -> list[int]:
        """The obstacle counts selected by ``plan.obstacles``."""
        return _all_or_one(self.obstacles, list(OBSTACLE_COUNTS), _selected_count)

    def placements(self) -> list[Placement]:
        """The placements selected by ``plan.placement`` (``all``: paper, then on_free_path)."""
        return [p for p in Placement if p != Placement.all] if self.placement == Placement.all else [self.placement]

    def variants(self) -> list[Variant]:
        """The variants selected by ``plan.variant`` (``all``: penalty, then exact)."""
        return [v for v in Variant if v != Variant.all] if self.variant == Variant.all else [self.variant]

    def window(self) -> BasisWindow | tuple[float, float]:
        """``plan.basis_window`` as a named window or ``(a, b)`` (checked at start-up)."""
        window = parse_basis_window(self.basis_window)
        assert window is not None  # __post_init__ checked it
        return window
