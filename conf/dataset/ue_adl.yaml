# Recorded Vicon data of two participants (shared/data/ue_adl): drinking,
# reaching and hair combing; skin-marker clusters, no chest plate.
name: ue_adl
source: ue_adl
subjects: [1, 2]
tasks: [12]
reps: 5
seed: 0
