"""Sweeps (``-m``): a failed job is marked and does not cut off the others.

In a sweep, a job whose run fails with a :class:`~pipeline.core.vocabulary.errors.PipelineError`
(a bad value in its part of the grid, a stage that processed nothing) writes
``FAILED`` (the error) into its job folder and returns, so the launcher goes on
with the other jobs; :class:`FailedJobs`, a Hydra callback, lists the failed
jobs when the sweep ends and makes the command exit with code 2.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger("pipeline")

FAILED_FILE = "FAILED"


def mark_failed(job_dir: Path, message: str) -> Path:
    """Write the job's error into ``<job dir>/FAILED``."""
    job_dir.mkdir(parents=True, exist_ok=True)
    path = job_dir / FAILED_FILE
    path.write_text(message.rstrip() + "\n")
    return path


def failed_jobs(sweep_dir: Path) -> list[Path]:
    """The job folders of a sweep marked failed."""
    return sorted(p.parent for p in Path(sweep_dir).rglob(FAILED_FILE))


class FailedJobs(Callback):
    """At the end of a sweep: name the failed jobs and exit with code 2 if there are any."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        failed = failed_jobs(Path(config.hydra.sweep.dir))
        if failed:
            for job in failed:
                log.error("sweep job failed: %s: %s", job, (job / FAILED_FILE).read_text().strip())
            log.error("%d sweep job(s) failed (each folder has a %s file); the others completed",
                      len(failed), FAILED_FILE)
            sys.exit(2)
