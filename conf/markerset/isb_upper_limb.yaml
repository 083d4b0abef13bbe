# An ISB upper-limb marker set (Wu et al. 2005, J. Biomech. 38:981), right arm: the ISB thorax
# (IJ, PX, C7, T8), one acromion marker, a 4-marker upper-arm cluster, and the ISB bony landmarks
# of the humerus, forearm and hand tracked in every trial (epicondyles, styloids, metacarpal heads).
# Several labels serve two roles: a segment or trunk marker in the movement trials and an anatomical
# landmark in the static trial (RAC, RLE, RME, RRS, RUS). Every key is described in
# pipeline/core/markers/markerset.py and in README.md ("Bringing a lab's data"). Rename the labels
# to your lab's spelling; the roles stay.
name: isb_upper_limb
description: ISB upper-limb markers (Wu et al. 2005), right arm; ISB thorax, acromion, upper-arm cluster, landmarks

files:                    # matched against each file's name (folders under dataset.recorded_dir are searched)
  # S<subject>_<task>_<trial>.c3d, e.g. S01_reach_2.c3d = subject 1, forward reaching, trial 2
  trial: '^S(?P<subject>\d+)_(?P<task>[a-z]+)_(?P<rep>\d+)\.(c3d|trc|csv)$'
  static: '^S(?P<subject>\d+)_static\.(c3d|trc|csv)$'   # the static trial: the landmarks' first estimates

tasks:                    # recorded task label -> the paper's closest task (Table 5)
  reach: {task: 9, label: forward reaching}
  drink: {task: 12, label: drinking from a glass}
  head: {task: 17, label: hand to the top of the head}
  across: {task: 18, label: reaching across to the left}

trunk:                    # the ISB thorax: its frame is the arm's base frame (ISB Z, X, Y = x right, y forward, z up)
  kind: isb_thorax
  ij: IJ                  # incisura jugularis (suprasternal notch), deepest point: the frame's origin
  px: PX                  # processus xiphoideus, the sternum's lowest point: with T8, the lower end of the thorax axis
  c7: C7                  # spinous process of the 7th cervical vertebra: with IJ, the upper end of the thorax axis
  t8: T8                  # spinous process of the 8th thoracic vertebra: with PX, the lower end
  acromion: RAC           # right acromion: most dorso-lateral point of the acromion, on the scapula (not fitted
                          # with the thorax); the shoulder centre follows its displacement (model.moving_shoulder)

segments:                 # each marker's place on its segment is measured in the subject's static trial
  upper_arm:
    # RUA1-4: a rigid plate or skin cluster on the lateral mid-humerus, away from the deltoid's bulge;
    # RLE, RME: the epicondyles (below), on the humerus too, so they track it in the trials
    markers: [RUA1, RUA2, RUA3, RUA4, RLE, RME]
    # Without a cluster (landmarks only): markers: [RLE, RME]; the chain then takes the humerus's
    # rotation from the epicondyles and the forearm.
  forearm:
    markers: [RRS, RUS]   # the styloids (below): they turn with the forearm in pronation-supination
  hand:
    markers: [RMC2, RMC5] # heads of the 2nd and 5th metacarpal, dorsal: the hand's flexion and deviation

landmarks:                # static trial: the joint centres' first estimates
  acromion: RAC           # no greater tubercle marked: shoulder = RAC moved model.acromion_inset_mm down
  lateral_epicondyle: RLE # most caudal point of the lateral epicondyle; elbow = mid-epicondyles,
  medial_epicondyle: RME  # most caudal point of the medial epicondyle;  lateral - medial = the elbow axis
  radial_styloid: RRS     # most caudal-lateral point of the radial styloid; wrist = mid-styloids,
  ulnar_styloid: RUS      # most caudal-medial point of the ulnar styloid;   radial - ulnar = pronation's zero

model:                    # the cluster marker model (pipeline/core/markers/clusters.py) and its options
  kind: cluster
  acromion_inset_mm: 50.0 # the gleno-humeral centre below the acromion marker (about 17 % of the
                          # acromion-to-elbow distance, Rab et al. 2002); calibration refines it
  moving_shoulder: true   # the shoulder centre follows RAC's displacement relative to the thorax
  functional_joints: false  # needs 3 markers on every segment (the forearm and hand have 2)
