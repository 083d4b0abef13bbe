# Joint ranges D_q of tasks beyond daily living (sport, wheelchair propulsion): arm=wide.
# The shoulder's full normal range of motion instead of the daily-living one (arm=adl): its
# extension (the hand pushed behind the hip, as on a push rim, or a racket's backswing), its
# abduction to the arm overhead, and its horizontal abduction behind the frontal plane.
# Joints as shared/ARM_MODEL.md defines them, rad, [low, high] for q1..q7 (sign conventions
# in conf/arm/adl.yaml).
#
# Source of the ranges: the normal shoulder range of motion of the American Academy of
# Orthopaedic Surgeons, "Joint Motion: Method of Measuring and Recording" (AAOS, Chicago, 1965),
# reproduced in the normative-value tables of goniometry texts (e.g. C. C. Norkin and D. J. White,
# "Measurement of Joint Motion: A Guide to Goniometry", F. A. Davis): flexion 0-180 deg,
# extension 0-60 deg, abduction 0-180 deg; horizontal extension (abduction) 0-45 deg and
# horizontal flexion (adduction) 0-135 deg, from the arm abducted 90 deg in the frontal plane.
# Each widened bound is the AAOS value plus about 10 deg (0.17 rad), the room that skin-marker
# and joint-centre errors need at the end of a range. Only the shoulder is widened: the elbow,
# forearm and wrist keep their daily-living ranges.
joint_limits_rad:
  - [-3.3, 1.5]   # q1: abduction to 189 deg (AAOS 180 + 9)
  - [-2.5, 1.6]   # q2: horizontal abduction to 53 deg behind the frontal plane (AAOS 45 + 8)
  - [-2.8, 1.7]   # q3: extension to 70 deg (AAOS 60 + 10); flexion as adl
  - [-0.3, 2.7]   # q4 elbow flexion / extension, as adl
  - [-2.2, 1.2]   # q5 pronation / supination, as adl
  - [-1.3, 1.3]   # q6 wrist flexion / extension, as adl
  - [-0.7, 1.0]   # q7 radial / ulnar deviation, as adl
