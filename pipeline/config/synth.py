"""Options of the synth stage."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SynthConfig:
    """Options of the synth stage (see its module in `pipeline/`)."""

    placeholder: bool = False  # to be replaced by the stage's real options
