"""Command line: ``python -m pipeline +stage=<name> [key=value ...]``."""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pipeline.config import register_configs
from pipeline.core.context import RunContext
from pipeline.core.errors import PipelineError

register_configs()
log = logging.getLogger("pipeline")


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    """Thin Hydra entry point: build the run context and hand over to the runner."""
    from pipeline import runner

    ctx = RunContext.from_config(cfg, HydraConfig.get().runtime.output_dir)
    try:
        runner.run(cfg, ctx)
    except PipelineError as exc:
        log.error("%s", exc)
        sys.exit(2)


if __name__ == "__main__":
    main()
