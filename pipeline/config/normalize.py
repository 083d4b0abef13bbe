"""Options of the normalize stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class NormalizeConfig:
    """Options of the normalize stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
