"""Options of the fpca stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FpcaConfig:
    """Options of the fpca stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
