"""Stage runner: which stages exist, in which order, and what each needs first.

A stage is a module with three functions:

* ``validate(cfg) -> None``: check the stage's options; raise
  :class:`~pipeline.core.errors.ConfigError` naming the key. Called for every
  stage of the run at start-up, before any work.
* ``inputs(cfg, ctx) -> list[Path]``: the files it reads that an earlier stage
  writes; a missing one stops the run at once, naming the stage to run first.
* ``run(cfg, ctx) -> None``: do the work.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from pipeline.config import Config, resolve_config
from pipeline.core.context import RunContext
from pipeline.core.errors import ConfigError, MissingInputError
from pipeline.stages import STAGE_NAMES, STAGES, StageSpec

log = logging.getLogger(__name__)


def stages_to_run(name: str) -> list[StageSpec]:
    """The stages selected by ``+stage=<name>`` (``all`` is every stage in order)."""
    if name == "all":
        return list(STAGES)
    for spec in STAGES:
        if spec.name == name:
            return [spec]
    raise ConfigError(f"unknown stage {name!r}; choose one of: all, {', '.join(STAGE_NAMES)}")


def producer_of(stage: str) -> str:
    """The stage that runs before ``stage`` (whose outputs it reads)."""
    i = STAGE_NAMES.index(stage)
    return STAGE_NAMES[i - 1] if i > 0 else stage


def run(cfg: Any, ctx: RunContext, on_start: Callable[[str], None] | None = None) -> None:
    """Validate every selected stage, then run them in order.

    ``cfg`` is the composed config (or its typed objects); the stages get the
    typed objects of :func:`pipeline.config.resolve_config`, whose range
    checks run here, before any stage starts. ``on_start(name)`` is called as
    each stage starts work (an error before the first call is a failed start).
    """
    cfg: Config = resolve_config(cfg)
    if cfg.stage is None:
        raise ConfigError(
            "no stage chosen: add +stage=<name> with <name> one of all, " + ", ".join(STAGE_NAMES)
        )
    specs = stages_to_run(cfg.stage.name)
    modules = [(spec, spec.load()) for spec in specs]
    for _, module in modules:
        module.validate(cfg)
    for i, (spec, module) in enumerate(modules):
        # In `all`, a stage's inputs come from the stages run before it.
        missing = [p for p in module.inputs(cfg, ctx) if not p.exists()]
        if missing:
            raise MissingInputError(
                f"stage {spec.name!r} needs {', '.join(str(p) for p in missing)}; "
                f"run `python -m pipeline +stage={producer_of(spec.name)}` first (or +stage=all)"
            )
        log.info("stage %s: %s", spec.name, spec.summary)
        if on_start is not None:
            on_start(spec.name)
        start = time.perf_counter()
        module.run(cfg, ctx)
        log.info("stage %s done in %.1f s", spec.name, time.perf_counter() - start)
