"""Column vocabulary shared by the artifacts.

Each artifact's own schema lives in its contract (:mod:`pipeline.core.artifacts`);
this module holds the names several of them share, so a reader can rely on
column names and units (in the names: ``_mm``, ``_rad``, ``_s``).
"""

from __future__ import annotations

JOINT_COLUMNS = tuple(f"q{i}" for i in range(1, 8))  # joint angles, rad
#: Arm point coordinates (mm): shoulder, elbow, wrist, hand centre (pipeline.core.arm.geometry.POINT_NAMES).
POSITION_COLUMNS = tuple(f"{p}_{c}_mm" for p in ("shoulder", "elbow", "wrist", "hand") for c in "xyz")

#: Per-frame quality bits of identified joint angles (``quality_flags``), set by the EKF.
FLAG_NO_MARKER = 1  # no usable marker this frame: the state is predicted / smoothed only
FLAG_SUPPORT_MISSING = 2  # a support had no usable marker: its segment's joints follow the prior
FLAG_CLAMPED = 4  # the estimate was clamped to the joint limits D_q
FLAG_UNCERTAIN = 8  # some joint's filtered std exceeds identify.uncertain_std_rad (poorly determined)
