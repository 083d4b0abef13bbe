"""Options of the calibrate stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class CalibrateConfig:
    """Options of the calibrate stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
