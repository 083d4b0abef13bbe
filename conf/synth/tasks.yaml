# Scripts of the 30 daily-living tasks (paper Table 5) for the synthetic generator.
# Each task is a sequence of phases between key poses (conf/synth/key_poses.yaml).
# Every trial starts and ends still at `rest`. Phase kinds:
#   reach / transport / return : minimum-jerk movement to key pose `to` (+ optional
#                                per-joint `offset` in rad, e.g. a cup tilt)
#   grasp / hold               : stay still (object grasped, released or held)
#   manipulate                 : oscillate joints `joints` around the current pose,
#                                `amplitude_rad` each, `cycles` times
# `duration_s` is the nominal phase duration; subjects and repetitions vary it.
tasks:
  1:  # Ok gesture (lifting hand from the table)
    - {kind: reach, to: hand_raised, offset: {q5: 0.5, q6: 0.2}, duration_s: 1.0}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.0}
  2:  # Thumb down (lifting hand from the table)
    - {kind: reach, to: hand_raised, offset: {q5: -0.6, q6: -0.2}, duration_s: 1.0}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.0}
  3:  # Exultation (arm up in the air, closed fist)
    - {kind: reach, to: arm_up, duration_s: 1.3}
    - {kind: hold, duration_s: 0.8}
    - {kind: return, to: rest, duration_s: 1.4}
  4:  # Hitchhiking (arm lateral in the frontal plane, elbow extended)
    - {kind: reach, to: lateral_out, duration_s: 1.3}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.3}
  5:  # Block out sun from own face
    - {kind: reach, to: eyes, duration_s: 1.2}
    - {kind: hold, duration_s: 1.2}
    - {kind: return, to: rest, duration_s: 1.2}
  6:  # Greet with open hand, moving the wrist (3 times)
    - {kind: reach, to: wave, duration_s: 1.1}
    - {kind: manipulate, joints: [q6], amplitude_rad: [0.45], cycles: 3, duration_s: 1.8}
    - {kind: return, to: rest, duration_s: 1.2}
  7:  # Military salute (lifted elbow)
    - {kind: reach, to: forehead, duration_s: 1.1}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.1}
  8:  # Stop gesture (arm along the sagittal plane, open palm)
    - {kind: reach, to: forward_out, offset: {q6: -0.9}, duration_s: 1.2}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.2}
  9:  # Pointing straight ahead (outstretched arm)
    - {kind: reach, to: forward_out, duration_s: 1.2}
    - {kind: hold, duration_s: 1.0}
    - {kind: return, to: rest, duration_s: 1.2}
  10:  # Silence gesture (index finger on the lips)
    - {kind: reach, to: lips, duration_s: 1.1}
    - {kind: hold, duration_s: 1.2}
    - {kind: return, to: rest, duration_s: 1.1}
  11:  # Suitcase: grasp the handle, lift it and place it on the floor
    - {kind: reach, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: floor_side, duration_s: 1.4}
    - {kind: grasp, duration_s: 0.4}
    - {kind: return, to: rest, duration_s: 1.4}
  12:  # Glass: grasp, drink for 3 s, put it back
    - {kind: reach, to: table_near, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: mouth, duration_s: 1.1}
    - {kind: transport, to: mouth, offset: {q6: 0.35, q5: 0.2}, duration_s: 0.6}
    - {kind: hold, duration_s: 2.4}
    - {kind: transport, to: table_near, duration_s: 1.1}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.9}
  13:  # Phone receiver to the ear for 3 s
    - {kind: reach, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: ear, duration_s: 1.2}
    - {kind: hold, duration_s: 3.0}
    - {kind: transport, to: table_right, duration_s: 1.2}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.8}
  14:  # Book from an overhead shelf, put on the table, open it right to left
    - {kind: reach, to: shelf, duration_s: 1.5}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: table_front, duration_s: 1.5}
    - {kind: manipulate, joints: [q2, q5], amplitude_rad: [0.25, 0.6], cycles: 1, duration_s: 1.2}
    - {kind: return, to: rest, duration_s: 1.1}
  15:  # Small cup by the handle, drink for 3 s
    - {kind: reach, to: table_right, offset: {q5: 0.3}, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: mouth, offset: {q5: 0.3}, duration_s: 1.1}
    - {kind: transport, to: mouth, offset: {q5: 0.3, q6: 0.3}, duration_s: 0.5}
    - {kind: hold, duration_s: 2.5}
    - {kind: transport, to: table_right, offset: {q5: 0.3}, duration_s: 1.1}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.8}
  16:  # Apple: mimic biting, put it back
    - {kind: reach, to: table_near, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: mouth, duration_s: 1.0}
    - {kind: hold, duration_s: 1.0}
    - {kind: transport, to: table_near, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.8}
  17:  # Hat from its top, on own head
    - {kind: reach, to: table_front, offset: {q6: -0.3}, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: transport, to: head_top, duration_s: 1.4}
    - {kind: hold, duration_s: 0.5}
    - {kind: return, to: rest, duration_s: 1.4}
  18:  # Cup from its top, lift, put on the left of the table
    - {kind: reach, to: table_front, offset: {q6: -0.3}, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: table_lift, duration_s: 0.7}
    - {kind: transport, to: table_left, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.2}
  19:  # Receive a tray straight ahead, put it in the middle of the table
    - {kind: reach, to: tray, duration_s: 1.1}
    - {kind: grasp, duration_s: 0.5}
    - {kind: transport, to: table_front, duration_s: 1.1}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.0}
  20:  # Key: extract it from a lock, put it on the left of the table
    - {kind: reach, to: lock, duration_s: 1.1}
    - {kind: grasp, duration_s: 0.4}
    - {kind: manipulate, joints: [q5], amplitude_rad: [0.5], cycles: 1, duration_s: 0.9}
    - {kind: transport, to: table_lift, duration_s: 0.8}
    - {kind: transport, to: table_left, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.2}
  21:  # Bottle: pour water into a glass, put the bottle back
    - {kind: reach, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: glass_pour, duration_s: 1.0}
    - {kind: transport, to: glass_pour, offset: {q5: 0.9}, duration_s: 0.8}
    - {kind: hold, duration_s: 1.0}
    - {kind: transport, to: glass_pour, duration_s: 0.8}
    - {kind: transport, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.8}
  22:  # Tennis racket: play a forehand (seated)
    - {kind: reach, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: racket_back, duration_s: 0.9}
    - {kind: transport, to: racket_front, duration_s: 0.55}
    - {kind: hold, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.3}
  23:  # Toothbrush: brush teeth (one left-right), put it in a holder on the right
    - {kind: reach, to: table_front, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: mouth, duration_s: 1.1}
    - {kind: manipulate, joints: [q2, q1], amplitude_rad: [0.2, 0.15], cycles: 1, duration_s: 1.0}
    - {kind: transport, to: table_right, duration_s: 1.2}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.8}
  24:  # Laptop: open the lid
    - {kind: reach, to: laptop_lid, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: transport, to: laptop_open, duration_s: 0.9}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.1}
  25:  # Pen on the right: draw a vertical line on the table (top to bottom)
    - {kind: reach, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: pen_far, duration_s: 1.0}
    - {kind: transport, to: pen_near, duration_s: 1.2}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.9}
  26:  # Pencil into a holder on the left
    - {kind: reach, to: table_front, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: table_lift, duration_s: 0.7}
    - {kind: transport, to: holder_left, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.1}
  27:  # Tea bag: out of the cup, onto the right of the table
    - {kind: reach, to: table_front, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.4}
    - {kind: transport, to: table_lift, duration_s: 0.7}
    - {kind: transport, to: table_right, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 0.7}
  28:  # Doorknob: turn it both ways and open the door
    - {kind: reach, to: door_knob, duration_s: 1.2}
    - {kind: grasp, duration_s: 0.4}
    - {kind: manipulate, joints: [q5], amplitude_rad: [0.6], cycles: 1, duration_s: 1.4}
    - {kind: transport, to: door_knob, offset: {q2: -0.25, q4: 0.45}, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.2}
  29:  # Tennis ball into a basket on the floor (right)
    - {kind: reach, to: table_front, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: transport, to: basket_floor, duration_s: 1.4}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.4}
  30:  # Bottle cap: unscrew it, place it overhead on a shelf
    - {kind: reach, to: cap_front, duration_s: 1.0}
    - {kind: grasp, duration_s: 0.3}
    - {kind: manipulate, joints: [q5], amplitude_rad: [-0.5], cycles: 2, duration_s: 1.6}
    - {kind: transport, to: shelf, duration_s: 1.5}
    - {kind: grasp, duration_s: 0.3}
    - {kind: return, to: rest, duration_s: 1.6}
