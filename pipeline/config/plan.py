"""Options of the plan stage (pipeline/plan/): scenarios, cost (17), Algorithm 1."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass
class PlanConfig:
    """Options of the plan stage; the scenario data (paper Tables 1-2) come from conf/plan/."""

    # -- which scenarios ------------------------------------------------------------------
    task: str = "all"  # T1 | T2 | T3 | T4 | all (comma-free: sweep with -m plan.task=T1,T2)
    obstacles: str = "all"  # 0 | 1 | 2 | all: obstacle count (paper Table 2)
    placement: str = "all"  # paper | on_free_path | all (obstacle centres; see pipeline/plan/scenarios.py)
    variant: str = "all"  # penalty (eq. 17 as printed) | exact (start/goal as equalities) | all
    # -- inputs -----------------------------------------------------------------------------
    basis: Optional[str] = None  # folder with basis.parquet/variance.parquet; default processed/fpca/<tag>
    basis_window: str = "reach"  # full (paper: u in [0, 1]) | reach (motion onset to end of reach, trajectory.reach_window) | auto (previous default: [0, b]) | "a,b"
    time_warp: str = "auto"  # auto (minjerk on a cropped window, linear on [0, 1]) | linear (paper) | minjerk (start/end at rest)
    # -- model ------------------------------------------------------------------------------
    duration_s: float = 1.5  # t'_fin of every planned motion (s)
    shoulder_mm: list[float] = field(default_factory=lambda: [180.0, -60.0, 110.0])  # shoulder in the chest-plate frame (nominal t of the marker model)
    upper_arm_mm: float = 300.0  # l_ua of the dummy human (ARM_MODEL.md)
    forearm_mm: float = 260.0  # l_fa of the dummy human
    # -- cost (17) and potential (18-19) ----------------------------------------------------
    rho: float = 0.1  # obstacle weight rho (rad^2 mm^2): cost = endpoint error (rad^2) + rho * sum 1/m_i^2
    potential: str = "penetration"  # penetration (pushes out of a penetrated sphere) | literal (eq. 19 as printed)
    penetration_weight: float = 10.0  # kappa of the quadratic penetration penalty (penetration form)
    softmin_mm: float = 2.0  # smooth-minimum temperature of m_i (0: hard minimum)
    weight_reg: float = 1.0e-4  # ridge lambda on the weights of components >= 2 (rad^2); 0 = the paper's cost
    rest_weight: float = 0.0  # weight (dimensionless) of the squared goal speed ||dq/du(1)||^2: arrive at rest (beyond the paper; no effect with time_warp minjerk, which arrives at rest)
    joint_limits: bool = True  # impose cfg.arm.joint_limits_rad as linear constraints (beyond the paper)
    min_delta: float = 0.01  # |S_k(1) - S_k(0)| below this counts as zero in the closed form
    # -- Algorithm 1 ------------------------------------------------------------------------
    smax: int = 4  # most components enrolled
    R_tol: float = 0.05  # stop when a new component lowers the cost by less than R_tol (relative)
    clearance_mm: float = 5.0  # a solution is "sufficiently far" when every m_i > R_i + clearance
    endpoint_tol_rad: float = 1.0e-3  # ... and start/goal errors are below this
    method: str = "slsqp"  # slsqp | trust-constr (scipy interior-point-like trust-region SQP)
    max_iter: int = 200  # iterations per local solve
    tol: float = 1.0e-9  # optimiser tolerance on the scaled cost
    n_eval: int = 100  # trajectory samples on which the potential is evaluated during optimisation
    n_limit: int = 100  # samples on which the joint limits are imposed
    limit_margin_rad: float = 0.005  # joint ranges shrunk by this in the optimisation (motion between samples)
    n_output: int = 200  # samples per trajectory in trajectories.parquet, figures, .rrd, and the dense checks
    # -- beyond the paper -------------------------------------------------------------------
    global_search: str = "on_failure"  # none | multistart (always) | on_failure (only when the local solve leaves an obstacle hit): restarts around the local optimum at the enrolled M
    global_starts: int = 8  # restarts of the multistart search
    global_sigma: float = 0.5  # std of the perturbation of the weights of components >= 2
    max_joint_speed_rad_s: float = 3.0  # joint speed limit of the time-optimal retiming (results: min_duration_s)
    max_joint_acc_rad_s2: float = 20.0  # joint acceleration limit of the same retiming
    # -- outputs ----------------------------------------------------------------------------
    figures: bool = True  # Fig. 10/11-like PNGs
    # -- scenario data ----------------------------------------------------------------------
    scenarios_file: str = "conf/plan/paper.yaml"  # paper Tables 1 (poses) and 2 (obstacles), relative to paths.root
