"""The synth stage: the synthetic Phase-Space marker dataset (the embedded default).

``python -m pipeline +stage=synth`` writes ``data/raw/<dataset.name>/<key>/`` (the raw
contract, :mod:`pipeline.core.artifacts.raw`): 16 arm markers (6 upper arm,
6 forearm, 4 hand rigid supports) and 4 chest-plate markers per frame, in the
lab frame, in mm, at 100 Hz, with noise and occlusion gaps; the true joint
angles and each subject's 14 parameters go to ``truth/``.

The dataset is a keyed output like every other stage's (:mod:`pipeline.runner`):
the key hashes :func:`settings`, the format version and the code, so a rerun
with the same settings reuses the dataset (``cached, key ...``), and other
settings under the same name make another key; both are kept, and
``data/raw/<dataset.name>/latest`` links the newest. ``cache.force=[synth]``
regenerates it.

With ``dataset.source=recorded`` the stage imports recordings instead: the
files of ``dataset.recorded_dir`` read as the marker-set file
``dataset.markerset`` describes (:mod:`pipeline.core.markers.markerset`,
:mod:`pipeline.stages.synth.importer`; ``dataset=ue_adl`` sets all three for
the shipped UE-ADL trials). ``synth.export=c3d`` (``trc``) also writes the
dataset as C3D (OpenSim TRC) files. The motion model is in ``motion.py``,
``scripts.py``, ``subjects.py``, ``measurement.py`` and ``generate.py``;
writing in ``writer.py``; reading recordings in ``formats.py``; the Rerun
recording in ``recording.py``.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from pipeline.config import Config
from pipeline.config.dataset import Source
from pipeline.config.synth import ExportFormat
from pipeline.core.artifacts.raw import dataset_lock
from pipeline.core.io.files import atomic_path
from pipeline.core.io.locks import exclusive_lock
from pipeline.core.runs import rrlog
from pipeline.core.runs.context import RunContext, subject_ids, task_ids
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.stages import spec_of
from pipeline.stages.synth import importer
from pipeline.stages.synth import recording as recording_module
from pipeline.stages.synth.library import markerset, recorded_dir, task_library
from pipeline.stages.synth.recording import log_recorded, log_recording
from pipeline.stages.synth.writer import (
    EXPORT_MARKERSET,
    EXPORT_RECORD,
    dataset_settings,
    export_folder,
    export_recordings,
    json_roundtrip,
    recorded_selection,
    write_dataset,
    write_recorded_dataset,
)

log = logging.getLogger(__name__)


def validate(cfg: Config) -> None:
    """Check the dataset selection, the generator's options and the scripts at start-up."""
    subject_ids(cfg.dataset.subjects)  # raises on a bad subject selection
    tasks = task_ids(cfg.dataset.tasks)
    if cfg.dataset.source == Source.recorded:
        if cfg.synth.export != ExportFormat.none:
            raise ConfigError(f"synth.export={cfg.synth.export} exports the synthetic dataset; "
                              "dataset.source=recorded is already a lab's recordings (use synth.export=none)")
        mset = markerset(cfg)
        importer.check_labels(recorded_selection(cfg, recorded_dir(cfg), mset), mset)
    else:
        library = task_library(cfg)
        unscripted = [t for t in tasks if t not in library.scripts]
        if unscripted:
            raise ConfigError(f"{cfg.synth.motion.scripts_file} has no script for task(s) {unscripted}")


def settings(cfg: Config) -> dict[str, Any]:
    """What the dataset depends on (its key, and so the key of everything computed from it): the
    generator's settings or, for recorded data, the marker set and each selected file's path, size
    and content hash (:func:`pipeline.stages.synth.writer.dataset_settings`)."""
    return json_roundtrip(dataset_settings(cfg))


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs synth reads: none (its spec's ``reads``); it reads only its config and scripts."""
    return spec_of(__name__).reads


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The synth stage reads only its config and scripts."""
    return []


def run(cfg: Config, ctx: RunContext) -> None:
    """Generate the dataset (or import the recordings) into ``ctx.out_dir``.

    The runner calls it only when the dataset of these settings is not there
    yet (or ``cache.force=[synth]``), with the temporary folder of the key,
    which becomes ``data/raw/<dataset.name>/<key>/`` when whole
    (:meth:`pipeline.core.runs.store.StageOutput.writing`): a run killed meanwhile
    leaves no half dataset, and two runs of the same settings at once both
    write, the first to finish wins.
    """
    start = time.perf_counter()
    writer = write_recorded_dataset if cfg.dataset.source == Source.recorded else write_dataset
    manifest = writer(cfg, ctx.out_dir)
    log.info("synth: wrote %d trials, %d frames in %.1f s", manifest["n_trials"], manifest["n_frames"],
             time.perf_counter() - start)


def finish(cfg: Config, ctx: RunContext) -> None:
    """Once the dataset ``ctx.raw_dir`` is in place (written or reused): its export and its Rerun recording.

    ``synth.export=c3d`` (``trc``) adds ``c3d/`` (``trc/``) to the dataset's
    folder if it is not there yet (not part of the key: the export is made
    from the dataset and changes none of its files); runs exporting under one
    dataset name take turns (its lock file,
    :func:`pipeline.core.artifacts.raw.dataset_lock`).
    """
    fmt, up = str(cfg.synth.export), str(cfg.synth.export_up)
    record = export_folder(ctx.raw_dir, fmt, up) / EXPORT_RECORD
    if cfg.synth.export != ExportFormat.none and not record.exists():
        with exclusive_lock(dataset_lock(ctx.dataset_dir)):
            if not record.exists():
                start = time.perf_counter()
                folder = export_recordings(ctx.raw_dir, fmt, up)
                markerset = "phase_space" if up == "+z" else folder / EXPORT_MARKERSET
                log.info("synth: exported the dataset as %s to %s in %.1f s (import it with dataset.source=recorded "
                         "dataset.markerset=%s dataset.recorded_dir=%s)", fmt.upper(), folder,
                         time.perf_counter() - start, markerset, folder)
    if not cfg.rerun.enabled:
        return
    # The recording depends only on the dataset, the rerun group and the code that draws it: kept beside the
    # processed outputs and linked into each run, so an unchanged run does not regenerate and redraw its trials.
    kept = _kept_recording(cfg, ctx)
    if not kept.exists():
        made = log_recorded(cfg, ctx) if cfg.dataset.source == Source.recorded else log_recording(cfg, ctx)
        assert made is not None  # both write the recording when rerun.enabled, as here
        kept.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(kept) as tmp:
            shutil.copy2(made, tmp)
    else:
        ctx.run_dir.mkdir(parents=True, exist_ok=True)
        # Stamped with this run's recording id if another run made it.
        rrlog.link_recording(kept, ctx.run_dir / "synth.rrd")
    log.info("synth: Rerun recording %s", ctx.run_dir / "synth.rrd")


def _kept_recording(cfg: Config, ctx: RunContext) -> Path:
    """``<processed>/synth/synth-<hash>.rrd``: the recording of this dataset (its key) and rerun settings, by this
    code."""
    digest = hashlib.sha256(json.dumps({"dataset": ctx.raw_dir.name, "rerun": asdict(cfg.rerun)}, sort_keys=True,
                                       default=str).encode())
    for module in (recording_module, rrlog):
        digest.update(Path(inspect.getfile(module)).read_bytes())
    return ctx.processed_dir / "synth" / f"synth-{digest.hexdigest()[:16]}.rrd"
