# Key poses of the synthetic daily-living movements: joint angles q1..q7 (rad,
# ARM_MODEL.md convention) of the nominal dummy human (300 / 260 / 80 mm).
# Four are the paper's Table 1 goal poses; the others (rest included) were found with
# tools/design_key_poses.py (hand-centre target + pull toward a natural seed
# posture, inside the joint ranges). Hand positions are from the shoulder:
# x right, y forward, z up. Each subject and repetition perturbs these.
key_poses:
  rest: [-0.75, -0.81, -1.25, 1.17, -1.46, -0.10, 1.00]  # hand resting on the table near the body, elbow flexed (seed: paper T.4 q0); hand at (180, 251, -401) mm
  table_near: [-0.25, -0.79, -0.78, 0.84, -1.52, -0.12, 0.71]  # object on the table just in front of the resting hand; hand at (170, 400, -370) mm
  table_left: [-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15]  # hand on the table, left (paper T.1 q_fin); hand at (-254, 464, -311) mm
  front_high: [0.65, -0.40, 0.07, 0.79, -1.32, 0.87, 0.63]  # hand in front at shoulder height (paper T.2 q_fin); hand at (-42, 534, 31) mm
  overhead: [-1.67, -0.68, -0.33, -0.21, -0.09, -0.26, 0.52]  # hand above the head (paper T.3 q_fin); hand at (184, 437, 413) mm
  face: [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59]  # hand at the face / mouth (paper T.4 q_fin); hand at (-120, 225, 25) mm
  table_front: [-0.14, -0.38, -0.65, 0.51, -1.21, 0.22, 0.58]  # object on the table straight ahead; hand at (40, 470, -370) mm
  table_right: [-0.36, -0.63, -0.82, 0.26, -1.25, 0.16, 0.54]  # object on the table, right side; hand at (300, 380, -390) mm
  table_lift: [-0.34, -0.67, -0.51, 1.07, -1.13, 0.38, 0.76]  # object lifted a little above the table; hand at (60, 451, -230) mm
  hand_raised: [-0.54, -0.89, -0.74, 1.12, -1.13, 0.38, 0.89]  # hand lifted from the table (gestures); hand at (170, 391, -251) mm
  mouth: [0.80, -0.53, -0.10, 2.15, -1.50, 0.53, 0.51]  # hand holding a glass/cup at the mouth; hand at (-150, 200, 90) mm
  lips: [0.80, -0.35, -0.16, 2.14, -1.51, 0.51, 0.52]  # index finger on the lips; hand at (-180, 170, 110) mm
  eyes: [1.04, -0.18, 0.01, 2.03, -1.48, 0.48, 0.42]  # palm covering the eyes; hand at (-150, 170, 199) mm
  ear: [1.37, -0.31, -0.02, 2.41, -1.31, 0.60, 0.23]  # receiver at the right ear; hand at (-41, 80, 159) mm
  forehead: [1.21, -0.12, 0.09, 2.08, -1.43, 0.50, 0.35]  # military salute at the forehead; hand at (-100, 140, 229) mm
  head_top: [1.10, 0.18, 0.27, 1.99, -1.40, 0.47, 0.29]  # hat placed on the head; hand at (-120, 80, 280) mm
  arm_up: [0.11, -0.01, 1.47, 0.05, -0.80, -0.01, 0.30]  # arm extended up in the air; hand at (40, 80, 630) mm
  shelf: [-1.72, -0.70, -0.26, -0.30, -0.12, -0.41, 0.82]  # book / cap on an overhead shelf; hand at (120, 421, 431) mm
  lateral_out: [-1.66, -0.01, -1.49, 0.16, -0.50, 0.01, 0.32]  # arm lateral in the frontal plane, parallel to the floor; hand at (631, 40, -20) mm
  forward_out: [-0.01, -0.15, -0.03, 0.14, -1.00, 0.01, 0.34]  # arm straight ahead along the sagittal plane; hand at (30, 631, -40) mm
  wave: [1.49, -0.54, 0.72, 1.72, -1.16, 0.50, 0.25]  # open hand raised for a greeting; hand at (120, 300, 200) mm
  tray: [0.65, -0.68, -0.17, 0.70, -1.36, 0.88, 0.69]  # receiving a tray straight ahead; hand at (20, 520, -170) mm
  lock: [0.72, -0.56, -0.19, 0.20, -1.37, 0.48, 0.41]  # key in a lock in front; hand at (80, 558, -259) mm
  door_knob: [0.64, -0.60, 0.12, 0.15, -1.34, 0.42, 0.33]  # doorknob in front right; hand at (259, 557, -119) mm
  floor_side: [-0.24, -0.64, -1.34, 0.01, -1.24, 0.02, 0.13]  # suitcase on the floor beside the chair; hand at (225, 118, -587) mm
  basket_floor: [-0.38, -0.78, -1.16, 0.00, -1.23, 0.01, 0.04]  # basket on the floor, right; hand at (385, 184, -477) mm
  racket_back: [-0.20, -1.20, -0.50, 0.30, -1.30, 0.20, 0.30]  # racket drawn back for a forehand; hand at (503, 303, -215) mm
  racket_front: [-0.29, -0.14, -0.18, 0.96, -0.70, 0.62, 0.26]  # forehand follow-through in front left; hand at (-201, 481, -120) mm
  glass_pour: [-0.63, -0.33, -0.45, 1.00, -0.72, 0.64, 0.33]  # bottle held over a glass; hand at (-20, 471, -231) mm
  pen_far: [-0.13, -0.30, -0.62, 0.20, -1.24, 0.11, 0.34]  # pen at the far end of a vertical line; hand at (120, 498, -369) mm
  pen_near: [-0.52, -0.67, -0.98, 0.97, -1.17, 0.34, 0.91]  # pen at the near end of a vertical line; hand at (120, 331, -386) mm
  laptop_lid: [-0.28, -0.56, -0.70, 0.93, -1.16, 0.33, 0.76]  # laptop lid, closed; hand at (30, 420, -330) mm
  laptop_open: [0.64, -0.86, -0.19, 0.96, -1.35, 1.00, 0.74]  # laptop lid, opened; hand at (30, 471, -170) mm
  cap_front: [-0.72, -0.36, -0.50, 1.26, -0.74, 0.70, 0.39]  # bottle cap held by the left hand in front; hand at (-41, 401, -241) mm
  holder_left: [-0.42, 0.14, -0.41, 0.75, -0.70, 0.50, 0.24]  # pencil holder, left of the table; hand at (-210, 441, -300) mm
