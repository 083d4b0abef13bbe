"""One contract per artifact: what each stage writes and the next stage reads.

Each module holds, for one artifact, its file or folder name, its Arrow
schema (units in the column names), its format version, its writer (atomic,
with a manifest beside it) and its reader (clear errors that name the file
and the stage that writes it). Stages import these contracts, never each
other.

============== ================= ===========================================
module         written by        artifact
============== ================= ===========================================
``raw``        synth             markers, static trials, manifest, truth
``calibration`` calibrate        the 14 parameters per subject (eq. 1-2), diagnoses
``joints``     identify          joint angles per frame, per-trial quality
``normalized`` normalize         curves on the normalised-time grid (eq. 4)
``fpca``       fpca              basis ``S_0..S_smax`` and scores (eq. 5-8)
``plan``       plan              results and trajectories (Tables 3-4)
============== ================= ===========================================

Every stage's rejections share one schema: :mod:`pipeline.core.artifacts.rejections`.
"""
