"""The identify stage: EKF joint-angle identification of every trial (paper eq. 3).

Reads the raw markers and the calibration (:mod:`pipeline.core.artifacts.calibration`);
writes the joints contract (:mod:`pipeline.core.artifacts.joints`:
``joints/subject-NN.parquet``, one partition per subject, and
``identify_trials.parquet``, the per-trial quality), ``identify_rejected.parquet``
(trials and subjects left out, and why) and ``identify.rrd`` in the run folder.
The filter is in :mod:`pipeline.stages.identify.ekf`, one subject's
identification and verdict in :mod:`pipeline.stages.identify.identification`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import Config
from pipeline.config.identify import IdentifyConfig
from pipeline.core.artifacts import calibration as calibration_artifact
from pipeline.core.artifacts.joints import PRODUCER, joints_folder, joints_table, joints_writer, write_trial_quality
from pipeline.core.artifacts.raw import MANIFEST, MARKERS_FILE
from pipeline.core.artifacts.rejections import Rejections, rejected_file
from pipeline.core.markers.models import MarkerModel
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.runs.context import RunContext, selection_settings
from pipeline.core.runs.parallel import check_scheduler
from pipeline.core.subjects.skeleton import SubjectFailure, SubjectJob, plan_subjects, run_subjects
from pipeline.core.vocabulary.errors import StageFailed
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages import spec_of
from pipeline.stages.identify.identification import LoggedTrial, SubjectIdentification, identify_markers
from pipeline.stages.identify.recording import write_recording

log = logging.getLogger(__name__)


def settings(cfg: Config) -> dict[str, Any]:
    """What the identification depends on (its output key): the selection, identify.*, arm.*, chest.*."""
    return {"selection": selection_settings(cfg.dataset, analysis=False), "identify": asdict(cfg.identify),
            "arm": asdict(cfg.arm), "chest": asdict(cfg.chest)}


def validate(cfg: Config) -> None:
    """The typed config's own checks (:class:`pipeline.config.identify.IdentifyConfig`); a Dask scheduler, if set,
    answers."""
    check_scheduler(cfg.compute)


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs identify reads: its spec's ``reads`` (the raw dataset, the calibration)."""
    return spec_of(__name__).reads


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The raw dataset and the calibrate stage's table."""
    return [ctx.raw_dir / MANIFEST, ctx.raw_dir / MARKERS_FILE,
            calibration_artifact.calibration_path(ctx.stage_dir("calibrate"))]


@dataclass(frozen=True)
class _SubjectArgs:
    """What identifying a subject's trials needs besides its markers (picklable)."""

    params: FloatArray
    identify: IdentifyConfig
    limits_rad: tuple[FloatArray, FloatArray]
    log_keys: frozenset[TrialKey]


def _identify(subject: int, model: MarkerModel, markers: SubjectMarkers, args: _SubjectArgs) -> SubjectIdentification:
    """One subject's identification, in a worker (:func:`pipeline.stages.identify.identification.identify_markers`)."""
    return identify_markers(subject, model, markers, args.params, args.identify, args.limits_rad, args.log_keys)


def run(cfg: Config, ctx: RunContext) -> None:
    """Identify every selected trial; write joints/, the trial table, the rejections and the recording."""
    start = time.perf_counter()
    plan = plan_subjects(cfg, ctx)
    calibration = calibration_artifact.read_calibration(ctx.stage_dir("calibrate"))
    limits = cfg.arm.limits_rad()
    rejected = Rejections(PRODUCER)
    jobs: list[SubjectJob[_SubjectArgs]] = []
    for inp in plan.inputs:
        if inp.subject not in calibration:
            rejected.add(inp.subject, f"subject {inp.subject} has no calibration "
                         f"(see {rejected_file(calibration_artifact.PRODUCER)})", logger=log)
            continue
        log_keys = frozenset(k for k in plan.logged_keys if k.subject == inp.subject)
        jobs.append(SubjectJob(inp, _SubjectArgs(calibration[inp.subject], cfg.identify, limits, log_keys)))
    quality = []
    logged: list[LoggedTrial] = []
    n_frames = 0
    with joints_writer(ctx.out_dir) as sink:
        for out in run_subjects(_identify, jobs, cfg, desc="identify", resume_dir=ctx.resume_dir):
            if isinstance(out, SubjectFailure):
                rejected.add(out.subject, out.reason, logger=log)
                continue
            for key, reason in out.rejected:
                rejected.add(key, reason, logger=log)
            quality.extend(out.quality)
            logged.extend(out.logged)
            if out.joints is not None:
                j = out.joints
                sink.write(out.subject, joints_table(j.keys, j.n_frames, j.time_s, j.q_rad, j.n_markers, j.flags))
                n_frames += out.n_frames
        rejected.write(ctx.out_dir)
        write_trial_quality(quality, ctx.out_dir)
        if not sink.partitions:
            # Leave any earlier joints/ in place: nothing new to replace it with.
            raise StageFailed(f"identify: no trial of {ctx.raw_dir} could be identified; see {rejected_file(PRODUCER)} "
                              "in the run folder")
    accepted = [r for r in quality if r.accepted]
    innov = np.array([r.innovation_rms_mm for r in accepted], dtype=float)
    log.info(
        "identify: %d trial(s), %d frames identified, %d rejected; innovation RMS median %.2f mm, max %.2f mm; %s "
        "(%.1f s)", len(accepted), n_frames, len(rejected), float(np.median(innov)), float(np.max(innov)),
        joints_folder(ctx.out_dir).name + "/", time.perf_counter() - start,
    )
    if plan.logged_keys:
        path = ctx.run_dir / "identify.rrd"
        write_recording(path, logged)
        log.info("identify: Rerun recording %s (in the run folder)", path.name)


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all identify makes."""
