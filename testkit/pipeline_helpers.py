"""Compose the pipeline's Hydra config and run stages in-process (for tests)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig

from pipeline import runner
from pipeline.config import CONF_DIR, CacheConfig, StageConfig, compose_config, resolve_config
from pipeline.core.artifacts.manifest import MANIFEST_SUFFIX, Manifest, write_manifest
from pipeline.core.io.files import read_json, write_json
from pipeline.core.runs.context import RunContext
from pipeline.core.runs.store import FILES, OUTPUT_FILE, StageOutput, contents
from pipeline.core.vocabulary.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
__all__ = [
    "CONF_DIR", "REPO", "STARTUP_ERRORS", "check_start_up", "compose_config", "data_overrides", "run_cli", "run_stage",
]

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
        "tracking.enabled=false",  # MLflow only in the tracking tests (tests/core/runs/test_tracking.py)
    ]


def check_start_up(stage: str, overrides: list[str]) -> None:
    """Compose, type and validate the config of ``+stage=<stage>`` as the command line does at start-up."""
    cfg = resolve_config(compose_config([f"+stage={stage}", *overrides]))
    for spec in runner.stages_to_run(stage):
        spec.load().validate(cfg)


def context_for(cfg, run_dir: Path) -> RunContext:
    """The run context of ``cfg`` with every stage's output folder filled in, as the runner does."""
    cfg = resolve_config(cfg)
    ctx = RunContext.from_config(cfg, run_dir)
    return runner.with_outputs(ctx, runner.stage_outputs(cfg, ctx, [spec.name for spec in runner.STAGES]))


def run_as(cfg, ctx: RunContext, stage: str, *, force: bool = False) -> RunContext:
    """Run ``+stage=<stage>`` through the runner with an already composed config (``force``: recompute it)."""
    cfg = resolve_config(cfg)
    cache = CacheConfig(force=[stage]) if force else cfg.cache
    return runner.run(replace(cfg, stage=StageConfig(name=stage), cache=cache), ctx)


def write_stage_output(ctx: RunContext, stage: str, write) -> Path:
    """Make ``write(folder)`` the complete output of ``stage`` for ``ctx``'s settings (e.g. hand-made joint angles)."""
    folder = ctx.stage_dir(stage)
    # home=folder.parent: for synth, data/raw/<name>.
    out = StageOutput(folder.parents[1], stage, folder.name, {"made_by": "a test"}, home=folder.parent)
    with out.writing() as tmp:
        write(tmp)
    return out.folder


def reseal(folder: Path) -> None:
    """Re-record the checksums of a complete output a test has edited on purpose (a damaged trial to process).

    Each artifact manifest under ``folder`` gets its files' checksums again, then ``output.json`` its list
    of every file's: the pipeline then takes the edit for the output's own content, as if a stage wrote it.
    """
    for path in folder.rglob(f"*{MANIFEST_SUFFIX}"):
        write_manifest(path.with_name(path.name[: -len(MANIFEST_SUFFIX)]), Manifest(**read_json(path)))
    description = read_json(folder / OUTPUT_FILE)
    description[FILES] = contents(folder)
    write_json(description, folder / OUTPUT_FILE)


def run_stage(stage: str, overrides: list[str], run_dir: Path) -> tuple[DictConfig, RunContext]:
    """Run ``+stage=<stage>`` in this process; returns the config and the run context
    (``ctx.stage_dir(<stage>)`` is where each stage's output for these settings is)."""
    cfg = compose_config([f"+stage={stage}", *overrides])
    ctx = RunContext.from_config(cfg, run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ctx = runner.run(cfg, ctx)
    return cfg, ctx


def run_cli(args: list[str], cwd: Path = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m pipeline ARGS`` in a subprocess (the real command line)."""
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
