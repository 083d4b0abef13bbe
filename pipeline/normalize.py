"""The normalize stage (not implemented yet)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .core.context import RunContext


def validate(cfg: Any) -> None:
    """Check this stage's options."""


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """Files this stage reads."""
    return []


def run(cfg: Any, ctx: RunContext) -> None:
    """Run the stage."""
    raise NotImplementedError("stage normalize is not implemented yet")
