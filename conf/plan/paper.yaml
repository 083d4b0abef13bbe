# Planning scenarios of the paper (read by the plan stage through plan.scenarios_file).
#
# tasks: Table 1, start (q0) and goal (q_fin) poses, rad, dof 1..7 (ARM_MODEL.md joint order).
# obstacles: Table 2, spheres [x_mm, y_mm, z_mm, radius_mm] in the chest-plate frame, for the
#   one-obstacle ("1") and two-obstacle ("2") scenarios. Table 2 gives one radius per row; in the
#   two-obstacle case it applies to both spheres of the row (the first sphere is the one-obstacle
#   sphere, with the two-obstacle radius).
# paper: the paper's own results beside which the report prints ours (Tables 3 and 4).
tasks:
  T1:
    text: right-to-left motion over a table
    q0: [-0.31, -0.58, -0.80, 0.47, -1.23, 0.22, 0.65]
    q_fin: [-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15]
  T2:
    text: towards a position in front
    q0: [0.09, -0.79, -0.62, 0.65, -1.50, 0.06, 0.76]
    q_fin: [0.65, -0.40, 0.07, 0.79, -1.32, 0.87, 0.63]
  T3:
    text: arm elevation above the head
    q0: [-0.48, -0.07, -0.71, 0.03, -0.86, 0.52, 0.47]
    q_fin: [-1.67, -0.68, -0.33, -0.21, -0.09, -0.26, 0.52]
  T4:
    text: reaching towards one's own face
    q0: [-0.28, -0.86, -0.92, 0.86, -1.52, -0.12, 0.77]
    q_fin: [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59]

obstacles:
  T1:
    "1": [[-167, 200, 323, 90]]
    "2": [[-167, 200, 323, 40], [-89, 96, 436, 40]]
  T2:
    "1": [[0, 220, 350, 50]]
    "2": [[0, 220, 350, 50], [70, 170, 135, 50]]
  T3:
    "1": [[313, 480, 321, 70]]
    "2": [[313, 480, 321, 70], [-2, 311, 353, 70]]
  T4:
    "1": [[-35, 202, 310, 40]]
    "2": [[-35, 202, 310, 40], [-168, 158, 322, 40]]

paper:
  # Table 3: number of fPCs M enrolled by Algorithm 1, per obstacle count.
  M:
    T1: {"0": 1, "1": 2, "2": 3}
    T2: {"0": 1, "1": 2, "2": 2}
    T3: {"0": 1, "1": 2, "2": 2}
    T4: {"0": 1, "1": 2, "2": 2}
  # Table 4: minimum arm-obstacle distance (mm) without / with obstacle avoidance, per obstacle.
  min_distance_without_oa:
    T1: {"1": [9.5], "2": [9.5, 129.5]}
    T2: {"1": [18], "2": [18, 75]}
    T3: {"1": [33.5], "2": [33.5, 121]}
    T4: {"1": [48], "2": [48, 119.5]}
  min_distance_with_oa:
    T1: {"1": [164], "2": [164, 147]}
    T2: {"1": [86.5], "2": [170, 92]}
    T3: {"1": [157], "2": [117.5, 107.5]}
    T4: {"1": [88.5], "2": [88.5, 122.5]}
  first_component_share: 0.96  # "the first fPC alone accounts for the 96% of the cost reduction"
  jerk_norm_rad: [7.92e-8, 8.53e-8]  # mean, std; "always lower than 5e-7 rad"
