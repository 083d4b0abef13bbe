"""Options of the identify stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class IdentifyConfig:
    """Options of the identify stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
