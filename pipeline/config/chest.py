"""The trunk reference frame (chest plate, or a cluster set's trunk markers), shared by calibrate and identify."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config.checks import require


@dataclass
class ChestFrameConfig:
    """How the per-frame rigid fit of the trunk reference markers is made (``chest.*``).

    See :func:`pipeline.core.markers.chest.arm_in_chest_frame`.
    """

    outlier_mm: float = 10.0  # a chest marker this far from the fitted plate is dropped (ghost / swap); inf disables
    smooth_frames: int = 11  # average the chest markers over this many frames before the fit (1: off; odd)
    max_gap_frames: int = 50  # frames without a plate fit in runs up to this long get an interpolated pose (0: off)

    def __post_init__(self) -> None:
        require(self.outlier_mm > 0, "chest.outlier_mm", self.outlier_mm, "must be > 0 (inf disables)")
        require(self.smooth_frames >= 1 and self.smooth_frames % 2 == 1, "chest.smooth_frames", self.smooth_frames,
                "must be an odd count >= 1")
        require(self.max_gap_frames >= 0, "chest.max_gap_frames", self.max_gap_frames, "must be >= 0")
