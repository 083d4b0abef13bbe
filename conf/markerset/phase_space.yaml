# The paper's Phase Space marker set, as the synthetic dataset has it (pipeline/core/markers/models.py):
# rigid supports of 6 + 6 + 4 markers on the upper arm, forearm and hand, and a 4-marker chest
# plate. Its file naming is that of the synthetic dataset's C3D or TRC export (synth.export=c3d or
# trc): S<subject>/S<subject>_T<paper task>_R<rep>.c3d (.trc). Every key is described in
# pipeline/core/markers/markerset.py and in README.md ("Bringing a lab's data").
name: phase_space
description: Phase Space rigid supports (paper) and chest plate; the synthetic dataset's C3D export

files:
  trial: '^S(?P<subject>\d+)_T(?P<task>\d+)_R(?P<rep>\d+)\.(c3d|trc|csv)$'
  # no static trial: the supports' layouts are known and calibration (eq. 1-2) starts from
  # model.nominal, as in the paper

tasks:                    # the file's T<nn> is the paper's task id (Table 5)
  "01": 1
  "02": 2
  "03": 3
  "04": 4
  "05": 5
  "06": 6
  "07": 7
  "08": 8
  "09": 9
  "10": 10
  "11": 11
  "12": 12
  "13": 13
  "14": 14
  "15": 15
  "16": 16
  "17": 17
  "18": 18
  "19": 19
  "20": 20
  "21": 21
  "22": 22
  "23": 23
  "24": 24
  "25": 25
  "26": 26
  "27": 27
  "28": 28
  "29": 29
  "30": 30

trunk:                    # the chest plate: its frame is the arm's base frame (x right, y forward, z up)
  kind: plate
  markers: [chest_1, chest_2, chest_3, chest_4]
  layout_mm:
    - [-50.0, 0.0, 40.0]
    - [50.0, 0.0, 40.0]
    - [-50.0, 0.0, -40.0]
    - [50.0, 12.0, -40.0]

segments:                 # support-local mm: x across the segment, y along it, z away from the skin
  upper_arm:
    markers: [upper_arm_1, upper_arm_2, upper_arm_3, upper_arm_4, upper_arm_5, upper_arm_6]
    layout_mm:
      - [-22.0, -40.0, 0.0]
      - [22.0, -40.0, 0.0]
      - [-22.0, 0.0, 12.0]
      - [22.0, 0.0, 12.0]
      - [-22.0, 40.0, 0.0]
      - [22.0, 40.0, 0.0]
  forearm:
    markers: [forearm_1, forearm_2, forearm_3, forearm_4, forearm_5, forearm_6]
    layout_mm:
      - [-20.0, -35.0, 0.0]
      - [20.0, -35.0, 0.0]
      - [-20.0, 0.0, 10.0]
      - [20.0, 0.0, 10.0]
      - [-20.0, 35.0, 0.0]
      - [20.0, 35.0, 0.0]
  hand:
    markers: [hand_1, hand_2, hand_3, hand_4]
    layout_mm:
      - [-25.0, -15.0, 0.0]
      - [25.0, -15.0, 0.0]
      - [-20.0, 18.0, 10.0]
      - [20.0, 18.0, 0.0]

model:
  kind: rigid_support     # the paper's 14 parameters (pipeline/core/markers/models.py)
  nominal:                # their first manual estimate (mm, rad): calibration refines it within D_p
    l_ua_mm: 300.0
    l_fa_mm: 260.0
    t_x_mm: 180.0
    t_y_mm: -60.0
    t_z_mm: 110.0
    upper_arm_along_mm: 150.0
    upper_arm_angle_rad: 1.5707963267948966
    upper_arm_radial_mm: 50.0
    forearm_along_mm: 170.0
    forearm_angle_rad: 0.0
    forearm_radial_mm: 40.0
    hand_along_mm: 55.0
    hand_angle_rad: 0.0
    hand_radial_mm: 25.0
