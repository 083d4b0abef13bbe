"""Design aid for ``conf/synth/key_poses.yaml``: joint angles for hand targets.

Solves a regularised inverse kinematics problem (hand-centre target plus a
pull toward a seed posture, inside the joint ranges) for the nominal dummy
human of ARM_MODEL.md (300 / 260 / 80 mm, origin at the shoulder), and prints
the poses as YAML. The synthetic generator does not run this: the key poses
are data in conf/, and this script only documents how they were derived.

Usage: python tools/design_key_poses.py
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from pipeline.config import ArmConfig
from pipeline.core.arm.chain import arm_points_jacobian, forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry

GEOMETRY = ArmGeometry(300.0, 260.0, 80.0)
LIMITS = np.array(ArmConfig().joint_limits_rad)

# name: (hand target in mm from the shoulder, or None to keep the seed posture; seed posture (rad); comment)
T4_0 = [-0.28, -0.86, -0.92, 0.86, -1.52, -0.12, 0.77]
T1_0 = [-0.31, -0.58, -0.8, 0.47, -1.23, 0.22, 0.65]
T1_F = [-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15]
T2_F = [0.65, -0.40, 0.07, 0.79, -1.32, 0.87, 0.63]
T3_F = [-1.67, -0.68, -0.33, -0.21, -0.09, -0.26, 0.52]
T4_F = [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59]
TARGETS = {
    "rest": ((180, 250, -400), T4_0, "hand resting on the table near the body, elbow flexed (seed: paper T.4 q0)"),
    "table_near": ((170, 400, -370), T4_0, "object on the table just in front of the resting hand"),
    "table_left": (None, T1_F, "hand on the table, left (paper T.1 q_fin)"),
    "front_high": (None, T2_F, "hand in front at shoulder height (paper T.2 q_fin)"),
    "overhead": (None, T3_F, "hand above the head (paper T.3 q_fin)"),
    "face": (None, T4_F, "hand at the face / mouth (paper T.4 q_fin)"),
    "table_front": ((40, 470, -370), T1_0, "object on the table straight ahead"),
    "table_right": ((300, 380, -390), T1_0, "object on the table, right side"),
    "table_lift": ((60, 450, -230), T1_0, "object lifted a little above the table"),
    "hand_raised": ((170, 390, -250), T1_0, "hand lifted from the table (gestures)"),
    "mouth": ((-150, 200, 90), T4_F, "hand holding a glass/cup at the mouth"),
    "lips": ((-180, 170, 110), T4_F, "index finger on the lips"),
    "eyes": ((-150, 170, 200), T4_F, "palm covering the eyes"),
    "ear": ((-40, 80, 160), T4_F, "receiver at the right ear"),
    "forehead": ((-100, 140, 230), T4_F, "military salute at the forehead"),
    "head_top": ((-120, 80, 280), [1.2, -0.1, 0.3, 2.0, -1.4, 0.5, 0.3], "hat placed on the head"),
    "arm_up": ((40, 80, 630), [0.0, 0.0, 1.45, 0.1, -0.8, 0.0, 0.3], "arm extended up in the air"),
    "shelf": ((120, 420, 430), T3_F, "book / cap on an overhead shelf"),
    "lateral_out": ((630, 40, -20), [-1.55, 0.0, -1.5, 0.05, -0.5, 0.0, 0.2],
                    "arm lateral in the frontal plane, parallel to the floor"),
    "forward_out": ((30, 630, -40), [0.0, 0.0, 0.0, 0.05, -1.0, 0.0, 0.2],
                    "arm straight ahead along the sagittal plane"),
    "wave": ((120, 300, 200), [1.2, -0.5, 0.5, 1.6, -1.2, 0.4, 0.3], "open hand raised for a greeting"),
    "tray": ((20, 520, -170), T2_F, "receiving a tray straight ahead"),
    "lock": ((80, 560, -260), T2_F, "key in a lock in front"),
    "door_knob": ((260, 560, -120), T2_F, "doorknob in front right"),
    "floor_side": ((230, 120, -600), T1_0, "suitcase on the floor beside the chair"),
    "basket_floor": ((420, 200, -520), T1_0, "basket on the floor, right"),
    "racket_back": (None, [-0.2, -1.2, -0.5, 0.3, -1.3, 0.2, 0.3], "racket drawn back for a forehand"),
    "racket_front": ((-200, 480, -120), T1_F, "forehand follow-through in front left"),
    "glass_pour": ((-20, 470, -230), T1_F, "bottle held over a glass"),
    "pen_far": ((120, 500, -370), T1_0, "pen at the far end of a vertical line"),
    "pen_near": ((120, 330, -385), T1_0, "pen at the near end of a vertical line"),
    "laptop_lid": ((30, 420, -330), T1_0, "laptop lid, closed"),
    "laptop_open": ((30, 470, -170), T2_F, "laptop lid, opened"),
    "cap_front": ((-40, 400, -240), T1_F, "bottle cap held by the left hand in front"),
    "holder_left": ((-210, 440, -300), T1_F, "pencil holder, left of the table"),
}


def solve(target: tuple[float, float, float], seed: list[float], pull: float = 0.15) -> np.ndarray:
    """Joint angles (7,), rad, that put the hand centre at ``target`` (mm), pulled toward ``seed``.

    ``pull`` weighs the seed term: each radian from the seed costs as much as
    ``100 * pull`` mm of hand error. The solution lies inside the joint ranges.
    """
    seed_q = np.array(seed, dtype=float)

    def residual(q: np.ndarray) -> np.ndarray:
        hand = forward_kinematics(q, GEOMETRY).hand_mm[0]
        return np.concatenate([hand - target, pull * 100.0 * (q - seed_q)])

    def jac(q: np.ndarray) -> np.ndarray:
        J = arm_points_jacobian(forward_kinematics(q, GEOMETRY))[0, 3]
        return np.vstack([J, pull * 100.0 * np.eye(7)])

    x0 = np.clip(seed_q, LIMITS[:, 0] + 1e-3, LIMITS[:, 1] - 1e-3)
    return least_squares(residual, x0, jac=jac, bounds=(LIMITS[:, 0], LIMITS[:, 1])).x


def main() -> None:
    for name, (target, seed, comment) in TARGETS.items():
        q = np.array(seed, dtype=float) if target is None else solve(target, seed)
        hand = forward_kinematics(q, GEOMETRY).hand_mm[0]
        values = ", ".join(f"{v:.2f}" for v in q)
        print(f"  {name}: [{values}]  # {comment}; hand at ({hand[0]:.0f}, {hand[1]:.0f}, {hand[2]:.0f}) mm")


if __name__ == "__main__":
    main()
