# Recorded Vicon data of two participants (shared/data/ue_adl), right arm:
# forward reaching (-> task 9), drinking (12), combing hair (17), reaching
# across (18); skin-marker clusters, no chest plate (see pipeline/synth/ue_adl.py).
name: ue_adl
source: ue_adl
subjects: [1, 2]
tasks: [9, 12, 17, 18]
reps: 5
seed: 0
