"""Options of the identify stage: the EKF of paper eq. 3 and its robustness checks."""

from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.config.checks import require


@dataclass
class IdentifyConfig:
    """Random-walk EKF (+ RTS smoother) from chest-frame markers to the 7 joint angles.

    The chest-plate frame options are ``chest`` (both stages use the same frame).
    A trial is rejected by what its identification achieved (the marker residual
    of the smoothed angles, angles pinned on the joint limits, frames without
    any marker), never by how many samples the gate left out.
    """

    # Q = diag(std^2): std of the random-walk increment w_k per frame (at the dataset's rate), q1..q7.
    process_std_rad: list[float] = field(default_factory=lambda: [0.003] * 7)
    measurement_std_mm: float = 0.5  # R = std^2 I: std of each marker coordinate
    initial_std_rad: float = 0.05  # P_0 = std^2 I around the initial state
    initial_frames: int = 5  # the initial state is a least-squares fit of this many first frames
    # refit a trial's initial state from more starts when its fit RMS exceeds this many times the
    # subject's median (or another start already fits better); null: the closed-form start only
    restart_ratio: float | None = 1.5
    smoother: bool = True  # Rauch-Tung-Striebel backward pass (false: the paper's forward filter)
    gate_mm: float = 15.0  # floor of the gate: a marker whose residual after the update exceeds the gate is left out
    # the gate adapts to the data: max(gate_mm, gate_sigmas * sigma), sigma a robust scale of the
    # trial's marker residuals (median distance / 1.538); 0: the fixed gate gate_mm
    gate_sigmas: float = 5.0
    uncertain_std_rad: float = 0.008  # flag frames where a joint's filtered std exceeds this (poorly determined)
    max_iterations: int = 3  # linearisations per update (1: plain EKF); extra ones only after big steps
    relin_tol_rad: float = 0.02  # re-linearise when the update step exceeds this
    max_unobserved_fraction: float = 0.5  # reject a trial with more frames than this without a usable marker
    # reject a trial whose RMS marker residual (smoothed angles, used samples) exceeds this
    max_residual_mm: float = 10.0
    # reject a trial with more frames than this pinned on a joint limit of D_q ...
    max_clamped_fraction: float = 0.5
    # ... whose pinned frames fit worse than this many times the subject's median trial residual
    clamped_residual_ratio: float = 1.5

    def __post_init__(self) -> None:
        require(len(self.process_std_rad) == 7 and all(v > 0 for v in self.process_std_rad),
                "identify.process_std_rad", list(self.process_std_rad), "must be 7 positive values (q1..q7)")
        for name in ("measurement_std_mm", "initial_std_rad", "gate_mm", "relin_tol_rad", "max_residual_mm",
                     "uncertain_std_rad", "clamped_residual_ratio"):
            require(getattr(self, name) > 0, f"identify.{name}", getattr(self, name), "must be > 0")
        require(self.gate_sigmas >= 0, "identify.gate_sigmas", self.gate_sigmas, "must be >= 0 (0: fixed gate)")
        require(self.restart_ratio is None or self.restart_ratio >= 1, "identify.restart_ratio", self.restart_ratio,
                "must be >= 1 or null (no restarts)")
        require(self.max_iterations >= 1, "identify.max_iterations", self.max_iterations, "must be >= 1")
        require(self.initial_frames >= 1, "identify.initial_frames", self.initial_frames, "must be >= 1")
        for name in ("max_unobserved_fraction", "max_clamped_fraction"):
            require(0.0 <= getattr(self, name) <= 1.0, f"identify.{name}", getattr(self, name), "must be in [0, 1]")
