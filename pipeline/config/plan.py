"""Options of the plan stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PlanConfig:
    """Options of the plan stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
