"""Sweeps (``-m``): a failed job is marked and does not cut off the others.

In a sweep, a job whose run fails with a :class:`~pipeline.core.vocabulary.errors.PipelineError`
(a bad value in its part of the grid, a stage that processed nothing) writes
``FAILED`` (the error) into its job folder and returns, so the launcher goes on
with the other jobs; :class:`FailedJobs`, a Hydra callback, lists the failed
jobs when the sweep ends and makes the command exit with code 2.
:class:`WorkersDieWithSweep`, another, makes the launcher's worker processes
end when the sweep's main process does.
"""

from __future__ import annotations

import logging
import os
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


#: Environment variable naming the sweep's main process to the launcher's workers (which inherit it).
SWEEP_PID_VAR = "PIPELINE_SWEEP_PID"


class WorkersDieWithSweep(Callback):
    """The joblib launcher's workers end when the sweep's main process ends (Linux).

    The launcher's loky workers, like the stages' own
    (:func:`pipeline.core.runs.parallel.die_with_parent`), are not told when
    the sweep's process is killed alone (``kill -9`` of its pid, an
    out-of-memory kill) and would go on with their jobs. The main process
    names itself in :data:`SWEEP_PID_VAR` before the launcher starts them;
    each job arms the parent-death signal in the worker it runs in. A job run
    in the main process itself (the basic launcher) arms nothing.
    """

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        os.environ[SWEEP_PID_VAR] = str(os.getpid())

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_pid = os.environ.get(SWEEP_PID_VAR, "")
        if sweep_pid.isdigit() and int(sweep_pid) != os.getpid() and os.getppid() in (int(sweep_pid), 1):
            from pipeline.core.runs.parallel import die_with_parent

            die_with_parent(int(sweep_pid))
