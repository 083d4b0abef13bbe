# The Vicon Plug-in Gait upper-body marker set, right arm: CLAV, STRN, C7, T10 on the thorax, RSHO on
# the shoulder, RUPA and RELB on the upper arm, RFRA and the wrist bar RWRA / RWRB on the forearm,
# RFIN on the hand. Plug-in Gait has no medial epicondyle and no greater tubercle: the elbow centre
# is found from RELB (model.elbow_inset_mm) and the shoulder centre from RSHO
# (model.acromion_inset_mm). The thorax is the ISB construction on Plug-in Gait's markers (CLAV for
# IJ, STRN for PX, T10 for T8), close to Plug-in Gait's own thorax. Every key is described in
# pipeline/core/markers/markerset.py and in README.md ("Bringing a lab's data").
name: plugin_gait_upper
description: Vicon Plug-in Gait upper body, right arm (CLAV, STRN, C7, T10, RSHO, RUPA, RELB, RFRA, RWRA, RWRB, RFIN)

files:                    # matched against each file's name (folders under dataset.recorded_dir are searched)
  # <subject>_<task>_<trial>.c3d as Nexus sessions are often named, e.g. P03_drink_1.c3d
  trial: '^P(?P<subject>\d+)_(?P<task>[a-z]+)_(?P<rep>\d+)\.(c3d|trc|csv)$'
  static: '^P(?P<subject>\d+)_static\.(c3d|trc|csv)$'   # the static (calibration) trial, elbow flexed (landmarks)

tasks:                    # recorded task label -> the paper's closest task (Table 5)
  reach: {task: 9, label: forward reaching}
  drink: {task: 12, label: drinking from a glass}
  head: {task: 17, label: hand to the top of the head}
  across: {task: 18, label: reaching across to the left}

trunk:                    # the thorax frame: ISB's construction (x right, y forward, z up here)
  kind: isb_thorax
  ij: CLAV                # clavicle marker on the jugular notch, where the clavicles meet the sternum: origin
  px: STRN                # sternum marker on the xiphoid process of the sternum: the lower front point
  c7: C7                  # spinous process of the 7th cervical vertebra: the upper back point
  t8: T10                 # spinous process of the 10th thoracic vertebra (Plug-in Gait's T10 stands for ISB's T8)
  acromion: RSHO          # right shoulder marker on the acromio-clavicular joint: the shoulder centre follows
                          # its displacement relative to the thorax (model.moving_shoulder)

segments:                 # each marker's place on its segment is measured in the subject's static trial
  upper_arm:
    markers: [RUPA, RELB] # RUPA: lateral upper arm between RSHO and RELB (the humerus's rotation);
                          # RELB: lateral epicondyle, on the elbow's axis
  forearm:
    markers: [RFRA, RWRA, RWRB]  # RFRA: dorsal forearm between elbow and wrist; RWRA / RWRB: the wrist
                                 # bar's thumb (radial) and little-finger (ulnar) ends, dorsal
  hand:
    markers: [RFIN]       # just proximal to the middle knuckle (2nd-3rd metacarpal head), dorsal

landmarks:                # static trial: the joint centres' first estimates
  acromion: RSHO          # no greater tubercle: shoulder = RSHO moved model.acromion_inset_mm down
  lateral_epicondyle: RELB  # no medial epicondyle: the elbow axis is the normal of the flexed static
                            # arm's plane, the centre model.elbow_inset_mm medial of RELB along it
  radial_styloid: RWRA    # wrist = mid wrist bar; RWRA - RWRB = pronation's zero
  ulnar_styloid: RWRB

model:                    # the cluster marker model (pipeline/core/markers/clusters.py) and its options
  kind: cluster
  acromion_inset_mm: 50.0 # the gleno-humeral centre below RSHO (Plug-in Gait itself offsets it from RSHO
                          # by each subject's measured shoulder offset); calibration refines it
  elbow_inset_mm: 35.0    # RELB to the elbow centre: half the elbow's width plus the marker's radius
  moving_shoulder: true   # the shoulder centre follows RSHO's displacement relative to the thorax
  functional_joints: false  # needs 3 markers on every segment (the upper arm has 2, the hand 1)
