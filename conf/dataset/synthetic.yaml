# The embedded default: synthetic Phase-Space markers, 33 subjects x 30 tasks x 3 reps.
name: synthetic
source: synthetic
subjects: 33
reps: 3
seed: 0
