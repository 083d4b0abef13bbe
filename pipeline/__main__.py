"""Command line: ``python -m pipeline +stage=<name> [key=value ...]``.

Importing this module only defines its functions (tests import them):
:func:`main` is the command line, from its start-up (the garbage collector
off, the MLflow helper started) to the runner, and it makes the heavy imports
(Hydra, the config, the runner) itself, once the helper process is starting.
"""

from __future__ import annotations

import atexit
import gc
import logging
import os
import shutil
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from omegaconf import DictConfig

log = logging.getLogger("pipeline")

#: Folders under the launch directory that hold run folders (kept even when a failed start empties them).
RUN_ROOTS = ("outputs/runs", "outputs/multirun")


def _collect_from_now_on(_: str) -> None:
    """Turn the garbage collector back on as the first stage starts work, the start-up heap frozen out of its passes.

    Stage work makes and drops large object graphs, so collection is on for
    it; the objects start-up made live to the end and need no scanning.
    """
    if not gc.isenabled():
        gc.freeze()
        gc.enable()


def exit_without_teardown(code: int = 0) -> None:
    """End the process once the run is complete, without the interpreter's teardown (0.5-1 s of freeing modules).

    Everything the run wrote is already closed and renamed into place; the
    process pool's idle workers are stopped (:func:`pipeline.core.runs.parallel.release_workers`),
    the ``atexit`` handlers (Rerun's, joblib's) and the log handlers still run
    and the standard streams are flushed. With a non-daemon thread still
    running, the process exits the normal way, which waits for it.
    """
    from pipeline.core.runs.parallel import release_workers

    release_workers()  # the process pool's idle workers (its manager thread would hold up the exit)
    if any(t is not threading.main_thread() and not t.daemon for t in threading.enumerate()):
        sys.exit(code)
    atexit._run_exitfuncs()
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def remove_failed_start(run_dir: Path, hydra_subdir: str | None, launch_dir: Path) -> None:
    """Remove what Hydra put in ``run_dir`` for a run that failed before any stage started work.

    Hydra creates the run folder, its ``.hydra/`` (``hydra_subdir``) and the
    log before :func:`main` runs; only those go (the log's file handlers are
    closed first), then the folder and its date folder if nothing else is in
    them (never ``outputs/runs`` itself nor anything outside it), so a folder
    chosen with ``hydra.run.dir`` that holds other files stays as it was.
    """
    run_dir = run_dir.resolve()
    root = logging.getLogger()
    for handler in list(root.handlers):
        filename = getattr(handler, "baseFilename", None)
        if filename and Path(filename).resolve().parent == run_dir:
            root.removeHandler(handler)
            handler.close()
            Path(filename).unlink(missing_ok=True)
    if hydra_subdir:
        shutil.rmtree(run_dir / hydra_subdir, ignore_errors=True)
    stops = [(launch_dir / r).resolve() for r in RUN_ROOTS]
    folder = run_dir
    while folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent
        if not any(stop in folder.parents for stop in stops):
            break


def main() -> None:
    """The command line: start-up, then Hydra composes the config (from ``sys.argv``) and runs :func:`task`.

    Start-up (imports, Hydra's config composition) makes many long-lived
    objects and no garbage worth collecting: the collector is off from here
    until the first stage starts work (:func:`_collect_from_now_on`). MLflow's
    ~2 s import starts first, in a helper process, beside everything after it
    (stopped if tracking is off).
    """
    gc.disable()
    from pipeline.core.runs import mlflow_sidecar

    mlflow_sidecar.prefetch()

    import hydra

    from pipeline.config import register_configs

    register_configs()
    hydra.main(version_base="1.3", config_path="../conf", config_name="config")(task)()


def task(cfg: DictConfig) -> None:
    """Thin Hydra task function: build the run context and hand over to the runner.

    A :class:`~pipeline.core.vocabulary.errors.PipelineError` prints one line
    and exits 2; when it comes before any stage started work (a bad value, a
    missing input), the run folder Hydra made for it is removed. In a sweep
    (``-m``) the failed job is marked instead (:mod:`pipeline.sweep`) and the
    other jobs go on.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from pipeline import runner
    from pipeline.core.runs.context import RunContext
    from pipeline.core.runs.tracking import RunTracker
    from pipeline.core.vocabulary.errors import PipelineError
    from pipeline.sweep import mark_failed

    hydra_cfg = HydraConfig.get()
    ctx = RunContext.from_config(cfg, hydra_cfg.runtime.output_dir)
    started: list[str] = []

    def on_start(name: str) -> None:
        _collect_from_now_on(name)
        started.append(name)

    tracker = RunTracker(cfg, ctx.run_dir, list(hydra_cfg.overrides.task))  # opens its store before the first stage
    try:
        runner.run(cfg, ctx, on_start=tracker.on_start(on_start))
    except PipelineError as exc:
        log.error("%s", exc)
        tracker.close("FAILED")
        if hydra_cfg.mode == RunMode.MULTIRUN:
            mark_failed(ctx.run_dir, str(exc))
            return
        if not started:
            remove_failed_start(ctx.run_dir, hydra_cfg.output_subdir, Path(hydra_cfg.runtime.cwd))
        sys.exit(2)
    except BaseException as exc:  # a crash or an interrupt: the MLflow run is ended, not left running
        tracker.close("FAILED" if isinstance(exc, Exception) else "KILLED")
        raise
    try:
        tracker.close("FINISHED")
    except PipelineError as exc:  # the run's work is done and kept; only its tracking failed
        log.error("%s", exc)
        sys.exit(2)


if __name__ == "__main__":
    main()
    exit_without_teardown(0)
