"""What a calibration says about its cause when it goes wrong: residuals by trial and marker, bounds hit, label swaps.

No I/O: :func:`diagnose` turns one subject's fit (:class:`~pipeline.stages.calibrate.calibration.CalibrationResult`)
and its markers into records the stage writes (``calibration_residuals.parquet``,
``calibration_swaps.parquet``; :mod:`pipeline.core.artifacts.calibration`) and sentences it logs and puts in a
rejection's detail:

* the fit's residual per trial and marker over the calibration frames (RMS of
  the marker distances, outliers included, so a trial or a marker that the
  robust loss set aside shows);
* every parameter within :data:`BOUND_TOLERANCE` of its ``D_p`` bound, with
  the ``calibrate.deviation_*`` key that sets the bound's width; every joint
  angle of the calibration frames within :data:`JOINT_TOLERANCE_RAD` of
  ``arm.joint_limits_rad``, with the index of the limit to widen;
* suspect label swaps (:func:`pipeline.core.markers.swaps.find_swap`) in
  every trial's clusters (segments with three or more markers), over all the
  trial's frames, not only the calibration frames.

A swap is reported, not acted on: the trial stays in the calibration (its
frames may not be among the calibration frames at all), the identify stage
judges each trial by its own residual, and the report names the labels to
fix in the recording.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.markers.models import SUPPORTS, MarkerModel, RigidSupportMarkerModel
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.markers.swaps import describe_permutation, find_swap
from pipeline.core.vocabulary.trials import key_label
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.calibrate.calibration import BOUND_TOLERANCE, CalibrationResult

#: A joint angle this close to its limit (rad) is pinned at ``arm.joint_limits_rad``.
JOINT_TOLERANCE_RAD = 1e-3
#: Worst trials and markers named in the log and in a rejection's detail.
N_WORST = 3


@dataclass(frozen=True)
class CalibrationDiagnosis:
    """One subject's diagnoses.

    Attributes
    ----------
    residuals : list of dict
        Rows of ``calibration_residuals.parquet`` (subject, task, rep, marker,
        n_samples, n_outliers, residual_rms_mm); empty if there was no fit.
    swaps : list of dict
        Rows of ``calibration_swaps.parquet`` (subject, task, rep, cluster,
        markers, permutation (None: no permutation fits), n_frames,
        n_frames_total, before_mm, after_mm).
    bounds : list of str
        Parameters at a ``D_p`` bound and joint angles at a limit, each with its key.
    """

    residuals: list[dict[str, Any]] = field(default_factory=list)
    swaps: list[dict[str, Any]] = field(default_factory=list)
    bounds: list[str] = field(default_factory=list)

    def worst_trials(self, n: int = N_WORST) -> list[tuple[str, float, int]]:
        """The ``n`` trials of highest residual RMS: (key label, RMS mm, samples)."""
        by_trial: dict[tuple[int, int, int], list[float]] = {}
        for r in self.residuals:
            acc = by_trial.setdefault((r["subject"], r["task"], r["rep"]), [0.0, 0.0])
            acc[0] += r["residual_rms_mm"] ** 2 * r["n_samples"]
            acc[1] += r["n_samples"]
        rows = [(key_label(*k), float(np.sqrt(s / c)), int(c)) for k, (s, c) in by_trial.items() if c]
        return sorted(rows, key=lambda t: -t[1])[:n]

    def worst_markers(self, n: int = N_WORST) -> list[tuple[str, float, int]]:
        """The ``n`` markers of highest residual RMS over every trial: (marker, RMS mm, outliers)."""
        by_marker: dict[str, list[float]] = {}
        for r in self.residuals:
            acc = by_marker.setdefault(r["marker"], [0.0, 0.0, 0.0])
            acc[0] += r["residual_rms_mm"] ** 2 * r["n_samples"]
            acc[1] += r["n_samples"]
            acc[2] += r["n_outliers"]
        rows = [(m, float(np.sqrt(s / c)), int(o)) for m, (s, c, o) in by_marker.items() if c]
        return sorted(rows, key=lambda t: -t[1])[:n]

    def swap_sentences(self) -> list[str]:
        """One sentence per suspect swap whose permutation fits."""
        return [
            f"{key_label(s['subject'], s['task'], s['rep'])} {s['cluster']}: labels {s['permutation']} "
            f"(cluster distances off the static layout by {s['before_mm']:.1f} mm RMS, {s['after_mm']:.1f} mm "
            f"relabelled, in {s['n_frames']} of {s['n_frames_total']} frames)"
            for s in self.swaps if s["permutation"] is not None
        ]

    def summary(self) -> str:
        """Worst trials and markers, bounds hit and swaps, as one line (a rejection's detail)."""
        parts = []
        if self.residuals:
            parts.append("worst trials " + ", ".join(f"{k} {v:.1f} mm" for k, v, _ in self.worst_trials()))
            parts.append("worst markers " + ", ".join(f"{m} {v:.1f} mm ({o} outliers)"
                                                     for m, v, o in self.worst_markers()))
        parts += self.bounds
        parts += [f"suspect label swap {s}" for s in self.swap_sentences()]
        return "; ".join(parts)


def residual_rows(subject: int, result: CalibrationResult, data: SubjectMarkers, names: tuple[str, ...],
                  outlier_mm: float) -> list[dict[str, Any]]:
    """The fit's residual per trial and marker over the calibration frames (rows of the residual table)."""
    sample = result.sample_residual_mm
    if sample is None or len(result.frames) == 0:
        return []
    trial_of = np.searchsorted(data.offsets, result.frames, side="right") - 1  # (N_p,)
    rows = []
    for i in np.unique(trial_of):
        d = sample[trial_of == i]  # (frames of trial i, m)
        seen = np.isfinite(d)
        count = seen.sum(axis=0)
        sq = np.where(seen, d, 0.0) ** 2
        out = (np.where(seen, d, 0.0) > outlier_mm).sum(axis=0)
        _, task, rep = data.keys[int(i)]
        for j in np.flatnonzero(count):
            rows.append({"subject": int(subject), "task": int(task), "rep": int(rep), "marker": names[j],
                         "n_samples": int(count[j]), "n_outliers": int(out[j]),
                         "residual_rms_mm": float(np.sqrt(sq[:, j].sum() / count[j]))})
    return rows


def bound_sentences(result: CalibrationResult, model: MarkerModel, lower_q: FloatArray, upper_q: FloatArray,
                    from_config: bool) -> list[str]:
    """Parameters within :data:`BOUND_TOLERANCE` of ``D_p`` and joint angles pinned at ``arm.joint_limits_rad``.

    ``from_config``: the first estimate ``p_0`` (the box's centre) is ``calibrate.initial_params`` rather than
    the marker model's own (the static trial's, or the nominal supports').
    """
    out = []
    lo, hi = result.lower_p, result.upper_p
    if lo is not None and hi is not None:
        keys = CalibrateConfig.deviation_keys()
        centre = "calibrate.initial_params" if from_config else "the marker model's first estimate"
        tol = BOUND_TOLERANCE * (hi - lo)
        for i, name in enumerate(model.param_names):
            v = float(result.params[i])
            side = "lower" if v - lo[i] <= tol[i] else "upper" if hi[i] - v <= tol[i] else None
            if side is None:
                continue
            bound = lo[i] if side == "lower" else hi[i]
            out.append(f"{name} = {v:.4g} at its {side} bound {bound:.4g} ({centre} {0.5 * (lo[i] + hi[i]):.4g} "
                       f"{'-' if side == 'lower' else '+'} {keys[i]}={0.5 * (hi[i] - lo[i]):g}): widen {keys[i]}")
    q = result.q_rad
    for j in range(q.shape[1]):
        for side, limit, k in (("lower", lower_q[j], 0), ("upper", upper_q[j], 1)):
            pinned = int(np.sum(np.abs(q[:, j] - limit) <= JOINT_TOLERANCE_RAD))
            if pinned:
                out.append(f"q{j + 1} at its {side} limit {limit:g} rad in {pinned} of {len(q)} calibration frames: "
                           f"widen arm.joint_limits_rad[{j}][{k}]")
    return out


def swap_rows(subject: int, model: MarkerModel, data: SubjectMarkers, tolerance_mm: float) -> list[dict[str, Any]]:
    """Suspect label swaps in every trial's clusters of three or more markers (rows of the swap table)."""
    rows = []
    for support in SUPPORTS:
        sl = model.support_slices[support]
        names = model.marker_names[sl]
        if not isinstance(model, RigidSupportMarkerModel) or len(names) < 3:
            continue  # a model without layouts, or a segment whose markers do not fix a rigid shape
        layout = model.layouts_mm[support]
        for i, key in enumerate(data.keys):
            found = find_swap(data.markers_mm[data.trial(i), sl], layout, tolerance_mm)
            if found is None:
                continue
            _, task, rep = key
            rows.append({
                "subject": int(subject), "task": int(task), "rep": int(rep), "cluster": support,
                "markers": ",".join(names),
                "permutation": None if found.permutation is None else describe_permutation(found.permutation, names),
                "n_frames": found.n_frames, "n_frames_total": found.n_frames_total,
                "before_mm": found.before_mm, "after_mm": found.after_mm,
            })
    return rows


def diagnose(subject: int, result: CalibrationResult | None, model: MarkerModel, data: SubjectMarkers,
             settings: CalibrateConfig, lower_q: FloatArray, upper_q: FloatArray) -> CalibrationDiagnosis:
    """Every diagnosis of one subject; ``result`` None when no fit could be made (swaps only)."""
    swaps = swap_rows(subject, model, data, float(settings.swap_tolerance_mm))
    if result is None:
        return CalibrationDiagnosis(swaps=swaps)
    return CalibrationDiagnosis(
        residuals=residual_rows(subject, result, data, model.marker_names, float(settings.outlier_mm)),
        swaps=swaps,
        bounds=bound_sentences(result, model, lower_q, upper_q, settings.initial_params is not None),
    )
