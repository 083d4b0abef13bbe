# The UE-ADL database's right-arm marker set (shared/data/ue_adl/README.md): Vicon, 100 Hz, mm;
# skin-marker clusters of 4 on the upper arm, forearm and hand, no chest plate. Every key is
# described in pipeline/core/markers/markerset.py and in README.md ("Bringing a lab's data").
name: ue_adl
description: UE-ADL database (Vicon), right arm, skin-marker clusters, sternum and acromion clusters

files:                    # matched against each file's name (folders under dataset.recorded_dir are searched)
  # ADL<participant><task><side><trial>.csv, e.g. ADL001DR1.csv = participant 1, drinking, right, trial 1
  trial: '^ADL(?P<subject>\d{3})(?P<task>[ACDF])(?P<side>[LR])(?P<rep>\d+)\.(csv|c3d|trc)$'
  static: '^ADL(?P<subject>\d{3})_static\.(csv|c3d|trc)$'   # the static trial, with the landmarks
  keep: {side: R}         # right-arm trials only (the left-arm files are skipped)
  ignore:                 # files that are not recordings
    - 'angles\.csv$'      # the database's own joint angles (ADLnnnXYkangles.csv)

tasks:                    # recorded task letter -> the paper's closest task (Table 5); a task of the
                          # lab's own would be {id: 101, name: ..., class: ... or null} (markerset.py)
  F: {task: 9, label: forward reaching (UE-ADL F)}
  A: {task: 18, label: reaching across (UE-ADL A)}
  D: {task: 12, label: drinking (UE-ADL D)}
  C: {task: 17, label: combing hair (UE-ADL C)}

trunk:                    # no chest plate: the base frame is built from the static trial
  kind: sternum_acromions
  sternum: STRN
  left_acromion: [LSHO1, LSHO2, LSHO3, LSHO4]
  right_acromion: [RSHO1, RSHO2, RSHO3, RSHO4]

segments:                 # each cluster's layout is measured in the subject's static trial
  upper_arm: {markers: [RUAR1, RUAR2, RUAR3, RUAR4]}
  forearm: {markers: [RLAR1, RLAR2, RLAR3, RLAR4]}
  hand: {markers: [RHAN1, RHAN2, RHAN3, RHAN4]}

extra_markers: [RFTP, RFB, RTHUM]   # fingertip, finger base, thumb: imported, not modelled

landmarks:                # static trial only: the joint centres' first estimates
  greater_tubercle: RGTH  # shoulder (moved model.shoulder_inset_mm medially)
  lateral_epicondyle: RLEP  # elbow = mid-epicondyles; lateral - medial = elbow axis
  medial_epicondyle: RMEP
  radial_styloid: RSPR    # wrist = mid-styloids
  ulnar_styloid: RSPU

lab:                      # the lab's axes: Vicon's z points up here (the default; OpenSim's is +y)
  up: +z                  # the import checks it against each subject's trunk in the static trial

model:                    # the cluster marker model (pipeline/core/markers/clusters.py) and its options
  kind: cluster
  shoulder_inset_mm: 25.0 # medial distance from the greater tubercle to the gleno-humeral centre
  moving_shoulder: true   # the shoulder centre follows the right acromion cluster (a translation of the chain's base)
  functional_joints: true # shoulder, elbow and wrist centres from the clusters' recorded motion (landmarks: first guess)
