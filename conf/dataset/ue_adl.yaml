# @package _global_
# Recorded Vicon data of the nine shipped participants (shared/data/ue_adl;
# 1-2 recorded both arms, 3-9 the right arm), right arm: forward reaching
# (-> task 9), drinking (12), combing hair (17), reaching across (18);
# skin-marker clusters, no chest plate. The marker set, the file
# naming and the task map are conf/markerset/ue_adl.yaml; the marker model is
# built from each subject's static trial (pipeline/core/markers/clusters.py).
dataset:
  name: ue_adl
  source: recorded
  recorded_dir: ${paths.shared}/data/ue_adl   # the folder of the recordings (more participants: point it elsewhere)
  markerset: ue_adl                           # conf/markerset/ue_adl.yaml
  subjects: [1, 2, 3, 4, 5, 6, 7, 8, 9]
  tasks: [9, 12, 17, 18]
  reps: 5
  seed: 0
# Skin clusters slide on the arm (the shoulder centre follows the right
# acromion cluster: ClusterMarkerSet.moving_shoulder): residuals of 7-11 mm,
# not the 1 mm of the rigid supports. Accept them, and use more calibration frames.
calibrate:
  n_frames: 20          # N_p
  max_residual_mm: 12.0 # inlier RMS above which a calibration is rejected
  outlier_mm: 30.0      # marker samples further than this are outliers
identify:
  max_residual_mm: 30.0 # per-trial residual RMS above which a trial is rejected
# The recorded protocol: leave one subject out. The evaluation's method settings
# below were chosen by leave-one-subject-out on these nine participants
# (tools/select_evaluate.py, which writes this block) and are frozen here.
evaluate:
  folds: 0              # leave one subject out
