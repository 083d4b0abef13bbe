"""The calibrate stage: per-subject calibration of the 14 marker-model parameters (paper eq. 1-2).

Reads the raw dataset of its settings, ``data/raw/<dataset>/<key>/`` (markers, manifest); writes the calibration
contract (:mod:`pipeline.core.artifacts.calibration`: ``calibration.parquet``,
one row per calibrated subject, and its diagnoses ``calibration_residuals.parquet``
and ``calibration_swaps.parquet``), ``calibrate_rejected.parquet`` (subjects that
could not be calibrated, each with the rule it broke and the measured value, and
the diagnoses in its detail) and ``calibrate.rrd`` in the run folder. The log
names the worst trials and markers, parameters and joint angles at a bound
(with the key to widen) and suspect label swaps. The math is in
:mod:`pipeline.stages.calibrate.calibration` (eq. 1-2),
:mod:`pipeline.stages.calibrate.diagnosis` (the diagnoses) and
:mod:`pipeline.stages.calibrate.subject` (one subject's fit and verdict).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import Config
from pipeline.config.arm import ArmConfig
from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.artifacts.calibration import PRODUCER, calibration_path, write_calibration, write_diagnoses
from pipeline.core.artifacts.raw import MANIFEST, MARKERS_FILE
from pipeline.core.artifacts.rejections import Rejections, rejected_file
from pipeline.core.markers.models import MarkerModel
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.runs.context import RunContext, selection_settings
from pipeline.core.runs.parallel import check_scheduler
from pipeline.core.subjects.skeleton import SubjectFailure, SubjectJob, plan_subjects, run_subjects
from pipeline.core.vocabulary.errors import StageFailed
from pipeline.core.vocabulary.trials import key_label
from pipeline.stages import spec_of
from pipeline.stages.calibrate.diagnosis import CalibrationDiagnosis
from pipeline.stages.calibrate.recording import write_recording
from pipeline.stages.calibrate.subject import SubjectCalibration, calibrate_markers

log = logging.getLogger(__name__)


def settings(cfg: Config) -> dict[str, Any]:
    """What the calibration depends on (its output key): the selection, calibrate.*, arm.*, chest.*, seed."""
    return {"selection": selection_settings(cfg.dataset, analysis=False), "calibrate": asdict(cfg.calibrate),
            "arm": asdict(cfg.arm), "chest": asdict(cfg.chest), "seed": int(cfg.seed)}


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs calibrate reads: its spec's ``reads`` (the raw dataset), whatever the config."""
    return spec_of(__name__).reads


def validate(cfg: Config) -> None:
    """The typed config's own checks (:class:`pipeline.config.calibrate.CalibrateConfig`); a Dask scheduler, if set,
    answers."""
    check_scheduler(cfg.compute)


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The raw dataset (synth stage)."""
    return [ctx.raw_dir / MANIFEST, ctx.raw_dir / MARKERS_FILE]


@dataclass(frozen=True)
class _SubjectArgs:
    """What calibrating a subject needs besides its markers (the same for every subject; picklable)."""

    calibrate: CalibrateConfig
    arm: ArmConfig
    seed: int


def _calibrate(subject: int, model: MarkerModel, markers: SubjectMarkers, args: _SubjectArgs) -> SubjectCalibration:
    """One subject's calibration, in a worker (:func:`pipeline.stages.calibrate.subject.calibrate_markers`)."""
    return calibrate_markers(subject, model, markers, args.calibrate, args.arm, args.seed)


def run(cfg: Config, ctx: RunContext) -> None:
    """Calibrate every selected subject; write the table, the rejections and the recording."""
    start = time.perf_counter()
    plan = plan_subjects(cfg, ctx)
    args = _SubjectArgs(cfg.calibrate, cfg.arm, int(cfg.seed))
    jobs = [SubjectJob(inp, args) for inp in plan.inputs]
    rejected = Rejections(PRODUCER)
    calibrated: list[SubjectCalibration] = []
    residuals: list[dict[str, Any]] = []
    swaps: list[dict[str, Any]] = []
    for out in run_subjects(_calibrate, jobs, cfg, desc="calibrate", resume_dir=ctx.resume_dir):
        if isinstance(out, SubjectFailure):
            rejected.add(out.subject, out.reason, logger=log)
            continue
        ok = out.row is not None
        residuals += [{**r, "calibrated": ok} for r in out.diagnosis.residuals]
        swaps += out.diagnosis.swaps
        if ok:
            calibrated.append(out)
            _log_diagnosis(out.subject, out.diagnosis)
        else:
            rejected.add(out.subject, out.reason or "unknown", out.diagnosis.summary() or None, logger=log)
    rejected.write(ctx.out_dir)
    write_diagnoses(residuals, swaps, ctx.out_dir)
    _log_worst(residuals, swaps)
    if not calibrated:
        # Of a failed stage only the rejections are kept (in the run folder); their details hold the diagnoses.
        raise StageFailed(f"calibrate: no subject of {ctx.raw_dir} could be calibrated; see {rejected_file(PRODUCER)} "
                          "in the run folder")
    table = write_calibration([o.row for o in calibrated], ctx.out_dir)
    rms = table["residual_rms_mm"].to_numpy()
    log.info(
        "calibrate: %d subject(s) calibrated, %d rejected; residual RMS median %.2f mm, max %.2f mm; %s (%.1f s)",
        len(calibrated), len(rejected), float(np.median(rms)), float(rms.max()), calibration_path(ctx.out_dir).name,
        time.perf_counter() - start,
    )
    if plan.logged_keys:
        # The subjects of the trials the other stages log.
        chosen = {k.subject for k in plan.logged_keys}
        path = ctx.run_dir / "calibrate.rrd"
        write_recording(path, [o for o in calibrated if o.subject in chosen])
        log.info("calibrate: Rerun recording %s (in the run folder)", path.name)


def _log_diagnosis(subject: int, diagnosis: CalibrationDiagnosis) -> None:
    """A calibrated subject's bounds hit and suspect swaps, as warnings (a rejected one has them in its detail)."""
    for sentence in diagnosis.bounds:
        log.warning("calibrate: %s: %s", key_label(subject), sentence)
    for sentence in diagnosis.swap_sentences():
        log.warning("calibrate: suspect label swap %s", sentence)


def _log_worst(residuals: list[dict[str, Any]], swaps: list[dict[str, Any]]) -> None:
    """The worst trials and markers of every subject's fit, and the clusters that disagree with no swap that fits."""
    every = CalibrationDiagnosis(residuals=residuals)
    if residuals:
        log.info("calibrate: highest residuals: trials %s; markers %s (calibration_residuals.parquet)",
                 ", ".join(f"{k} {v:.2f} mm" for k, v, _ in every.worst_trials()),
                 ", ".join(f"{m} {v:.2f} mm ({o} outliers)" for m, v, o in every.worst_markers()))
    unexplained = [s for s in swaps if s["permutation"] is None]
    if unexplained:
        log.info("calibrate: %d trial cluster(s) off their static layout with no relabelling that fits "
                 "(calibration_swaps.parquet; calibrate.swap_tolerance_mm)", len(unexplained))


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all calibrate makes."""
