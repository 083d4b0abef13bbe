"""One subject's calibration from its chest-frame markers: the fit of eq. 1 and its verdict (no I/O).

With a moving shoulder (:mod:`pipeline.core.markers.shoulder`) the model of
frame ``k`` is ``f(q_k, p_G) + b_k``, ``b_k`` the measured translation of the
chain's base; eq. 1 is fitted to ``y_k - b_k`` (the same residuals), and the
shoulder offset ``t`` it estimates is the joint centre at the shoulder
cluster's static position, i.e. the centre's offset from the cluster.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from pipeline.config.arm import ArmConfig
from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.markers.models import MarkerModel
from pipeline.core.markers.shoulder import markers_for_chain
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.calibrate.calibration import calibrate_subject, verdict
from pipeline.stages.calibrate.diagnosis import CalibrationDiagnosis, diagnose


@dataclass(frozen=True)
class CalibrationRow:
    """One calibrated subject (a row of ``calibration.parquet``).

    Attributes
    ----------
    subject : int
    params : array, shape (14,)
        ``p_G`` in :data:`~pipeline.core.markers.models.PARAM_NAMES` order (mm, rad).
    residual_rms_mm : float
        Inlier RMS marker distance of the fit.
    n_frames_used, n_residuals, n_outliers, nfev : int
        N_p used, marker samples, samples beyond ``calibrate.outlier_mm``, residual evaluations.
    at_bounds : tuple of str
        Parameters that ended on a ``D_p`` bound.
    status : str
        The optimiser's message.
    """

    subject: int
    params: FloatArray
    residual_rms_mm: float
    n_frames_used: int
    n_residuals: int
    n_outliers: int
    nfev: int
    at_bounds: tuple[str, ...]
    status: str


@dataclass(frozen=True)
class SubjectCalibration:
    """A calibrated subject (``row``), or why it is not (``reason``), and what its recording shows.

    Attributes
    ----------
    subject, n_trials : int
    row : CalibrationRow or None
    reason : str or None
    frames_mm : array, shape (N_p, m, 3), or None
        Measured (trunk-frame) markers at the calibration frames.
    q_rad : array, shape (N_p, 7), or None
        Their fitted poses.
    base_offset_mm : array, shape (N_p, 3), or None
        The chain's base translation at those frames (a moving shoulder; zero if fixed).
    model : MarkerModel or None
        The subject's marker model (cluster sets differ per subject).
    diagnosis : CalibrationDiagnosis
        Residuals by trial and marker, bounds hit and suspect label swaps
        (:mod:`pipeline.stages.calibrate.diagnosis`), rejected subjects' too.
    """

    subject: int
    n_trials: int
    row: CalibrationRow | None
    reason: str | None
    frames_mm: FloatArray | None = None
    q_rad: FloatArray | None = None
    model: MarkerModel | None = None
    base_offset_mm: FloatArray | None = None
    diagnosis: CalibrationDiagnosis = field(default_factory=CalibrationDiagnosis)


def calibrate_markers(subject: int, model: MarkerModel, data: SubjectMarkers, settings: CalibrateConfig,
                      arm: ArmConfig, seed: int) -> SubjectCalibration:
    """Fit ``p_G`` and the poses of N_p frames for one subject (runs in a worker).

    The subject's random stream (restarts) is seeded by ``seed * 1000 + subject``,
    so a subject's result does not depend on which others run.
    """
    p0 = (model.nominal_params.copy() if settings.initial_params is None
          else np.asarray(settings.initial_params, dtype=float))
    lower, upper = arm.limits_rad()
    markers = markers_for_chain(data.markers_mm, data.base_motion)
    try:
        # One BLAS thread: the workers already use every core.
        with threadpool_limits(1):
            result = calibrate_subject(markers, model, p0, np.asarray(settings.deviations(), dtype=float),
                                       lower, upper, settings, seed=seed * 1000 + subject)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return SubjectCalibration(subject, data.n_trials, None, f"calibration failed: {exc}",
                                  diagnosis=diagnose(subject, None, model, data, settings, lower, upper))
    diagnosis = diagnose(subject, result, model, data, settings, lower, upper)
    broken = verdict(result, settings)
    if broken:
        return SubjectCalibration(subject, data.n_trials, None, "calibration rejected: " + "; ".join(broken),
                                  diagnosis=diagnosis)
    row = CalibrationRow(
        subject=subject, params=result.params, residual_rms_mm=result.residual_rms_mm, n_frames_used=len(result.frames),
        n_residuals=result.n_residuals, n_outliers=result.n_outliers, nfev=result.nfev,
        at_bounds=tuple(result.at_bounds), status=result.status,
    )
    base_offset_mm = None if data.base_motion is None else data.base_motion.offset_mm[result.frames]
    return SubjectCalibration(subject, data.n_trials, row, None, frames_mm=data.markers_mm[result.frames],
                              q_rad=result.q_rad, model=model, base_offset_mm=base_offset_mm, diagnosis=diagnosis)
