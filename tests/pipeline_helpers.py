"""Compose the pipeline's Hydra config and run stages in-process (for tests)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig

from pipeline import runner
from pipeline.config import CONF_DIR, compose_config, resolve_config
from pipeline.core.context import RunContext
from pipeline.core.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
__all__ = ["CONF_DIR", "REPO", "STARTUP_ERRORS", "check_start_up", "compose_config", "data_overrides", "run_cli", "run_stage"]

#: What a bad option raises at start-up: a value outside a choice fails while
#: Hydra composes the config; a range or consistency check raises ConfigError.
STARTUP_ERRORS = (ConfigError, ConfigCompositionException)


def data_overrides(root: Path, name: str = "tiny") -> list[str]:
    """Overrides that keep a test's dataset and outputs under ``root``."""
    return [
        f"paths.root={REPO}",
        f"paths.raw={root / 'raw'}",
        f"paths.processed={root / 'processed'}",
        f"dataset.name={name}",
        "compute.n_jobs=1",
        "compute.progress=false",
    ]


def check_start_up(stage: str, overrides: list[str]) -> None:
    """Compose, type and validate the config of ``+stage=<stage>`` as the command line does at start-up."""
    cfg = resolve_config(compose_config([f"+stage={stage}", *overrides]))
    for spec in runner.stages_to_run(stage):
        spec.load().validate(cfg)


def run_stage(stage: str, overrides: list[str], run_dir: Path) -> tuple[DictConfig, RunContext]:
    """Run ``+stage=<stage>`` in this process; returns the config and run context."""
    cfg = compose_config([f"+stage={stage}", *overrides])
    ctx = RunContext.from_config(cfg, run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    runner.run(cfg, ctx)
    return cfg, ctx


def run_cli(args: list[str], cwd: Path = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m pipeline ARGS`` in a subprocess (the real command line)."""
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
