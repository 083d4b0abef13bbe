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
# The recorded protocol: leave one subject out. The method settings below were chosen by
# leave-one-subject-out on the shipped participants (tools/select_evaluate.py --write, which
# writes this block; the evaluate report repeats evaluate.selection).
evaluate:
  folds: 0              # leave one subject out
  n_components: 12
  shrinkage: 0.8
  min_group_trials: 10
  personal_shrinkage: 0.9
  personal_between_scale: 4.0
  segments:
    lowpass_hz: 4.0
    dip_prominence: 0.2
    stop_frac: 0.05
  promp:
    n_weights_per_dim: 8
    covariance: per_joint
  dmp:
    n_weights_per_dim: 40
    alpha_y: 15.0
    smooth_scaling: false
  selection_note: "Each setting was chosen by leave-one-subject-out on the 9 participants of `dataset=ue_adl` (174 segments), one setting at a time in the order below, each from the earlier choices (`tools/select_evaluate.py`); the figures are median joint RMSE (deg)."
  selection:
    - {setting: "evaluate.segments.lowpass_hz", candidates: "4.0 (3.67; 174 segments), 6.0 (4.11; 169 segments), 10.0 (3.80; 164 segments)", chosen: "4.0", criterion: "human_repeat median, among rules keeping the most segments"}
    - {setting: "evaluate.segments.dip_prominence", candidates: "0.1 (3.88; 173 segments), 0.2 (3.67; 174 segments), 0.3 (3.70; 175 segments)", chosen: "0.2", criterion: "human_repeat median, among rules keeping the most segments"}
    - {setting: "evaluate.segments.stop_frac", candidates: "0.03 (3.89; 174 segments), 0.05 (3.67; 174 segments), 0.1 (3.67; 174 segments)", chosen: "0.05", criterion: "human_repeat median, among rules keeping the most segments"}
    - {setting: "evaluate.n_components", candidates: "2 (4.86, beaten by 3 and 4 and 6 and 8 and 10 and 12 and 16 and 20), 3 (4.65, beaten by 4 and 6 and 8 and 10 and 12), 4 (4.59, beaten by 6 and 8 and 10 and 12), 6 (4.49, beaten by 8 and 10), 8 (4.34), 10 (4.30), 12 (4.23), 16 (4.24), 20 (4.32, beaten by 12 and 16)", chosen: "12", criterion: "fpca_map (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.shrinkage", candidates: "null (Ledoit-Wolf) (4.23), 0.3 (4.63, beaten by null (Ledoit-Wolf) and 0.5 and 0.8 and 0.9), 0.5 (4.51, beaten by 0.8), 0.8 (4.22), 0.9 (4.27), 1.0 (4.41, beaten by null (Ledoit-Wolf) and 0.8 and 0.9)", chosen: "0.8", criterion: "fpca_map (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.min_group_trials", candidates: "5 (4.22), 10 (4.22), 20 (4.22), 30 (4.22), 60 (4.27)", chosen: "10", criterion: "fpca_map (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.personal_shrinkage", candidates: "null (Ledoit-Wolf) (3.31), 0.3 (3.63, beaten by null (Ledoit-Wolf) and 0.5 and 0.8 and 0.9 and 1.0), 0.5 (3.50, beaten by null (Ledoit-Wolf) and 0.8 and 0.9), 0.8 (3.26), 0.9 (3.18), 1.0 (3.11, beaten by 0.8 and 0.9)", chosen: "0.9", criterion: "fpca_map_personal k=2 (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.personal_between_scale", candidates: "0.5 (3.27, beaten by 1.0 and 2.0 and 4.0), 1.0 (3.18), 2.0 (3.06), 4.0 (3.05), 10.0 (3.12, beaten by 2.0 and 4.0)", chosen: "4.0", criterion: "fpca_map_personal k=2 (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.promp.n_weights_per_dim", candidates: "5 (4.84, beaten by 8 and 10 and 15), 8 (4.61), 10 (4.61), 15 (4.61, beaten by 10)", chosen: "8", criterion: "promp (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.promp.covariance", candidates: "per_joint (4.61), full (6.10, beaten by per_joint)", chosen: "per_joint", criterion: "promp (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.dmp.n_weights_per_dim", candidates: "5 (6.57), 10 (6.53), 20 (6.53), 40 (6.53)", chosen: "40", criterion: "dmp (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.dmp.alpha_y", candidates: "5.0 (6.26, misses the goal), 10.0 (4.74, misses the goal), 15.0 (5.33), 25.0 (6.53, beaten by 15.0), 50.0 (8.00, beaten by 15.0 and 25.0)", chosen: "15.0", criterion: "dmp (per_task) median, among candidates no other beats trial by trial"}
    - {setting: "evaluate.dmp.smooth_scaling", candidates: "False (5.33), True (4.66, misses the goal)", chosen: "False", criterion: "dmp (per_task) median, among candidates no other beats trial by trial"}
