# Joint ranges D_q of daily living (the default): arm=adl. The same values as the schema's
# defaults (pipeline/config/arm.py, ArmConfig), restated so the two presets read side by side.
# Joints as shared/ARM_MODEL.md defines them, rad, [low, high] for q1..q7. With the arm hanging
# (q3 = -pi/2): abduction is -q1; shoulder extension is -(q3 + pi/2); from the forward-horizontal
# zero pose, horizontal abduction is -q2 (-pi/2: the arm lateral, in the frontal plane).
# These ranges cover the paper's 30 daily-living tasks; they exclude shoulder extension behind
# the trunk (q3 >= -1.7: 7 deg past the hanging arm). Tasks beyond daily living: arm=wide.
joint_limits_rad:
  - [-3.0, 1.5]   # q1 shoulder, about the forward axis (abduction to 172 deg)
  - [-1.8, 1.6]   # q2 shoulder, horizontal swing (horizontal abduction to 13 deg behind the frontal plane)
  - [-1.7, 1.7]   # q3 shoulder, elevation / depression (flexion to 187 deg, extension to 7 deg)
  - [-0.3, 2.7]   # q4 elbow flexion / extension
  - [-2.2, 1.2]   # q5 pronation / supination
  - [-1.3, 1.3]   # q6 wrist flexion / extension
  - [-0.7, 1.0]   # q7 radial / ulnar deviation
