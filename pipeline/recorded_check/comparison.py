"""Identified joint angles against a database's own angles: alignment, lagged fit, summary (no I/O).

A database's angles (UE-ADL: ``ADLnnnXYkangles.csv``) come from another model,
another convention and another processing chain: they are trimmed to the
movement (onset/offset at 3 % of peak finger speed), low-pass filtered, and
sampled at the database's rate. So the comparison

1. puts the reference on our sampling grid (:func:`resample`);
2. finds where in our trial the reference starts: the *nominal lag*, from the
   fingertip speed, the quantity the database trimmed by
   (:func:`speed_alignment`: the lag at which our fingertip speed, from the raw
   markers, best correlates with the database's finger-speed column; only
   its shape is used, its unit is not stated);
3. searches the best lag within ``max_lag`` frames of the nominal one
   (:func:`lagged_correlation`, :func:`best_lag_fit`): the two models'
   angles may lead or lag each other by a few frames, but a search over the
   whole trial can lock onto another repetition of a periodic movement;
4. measures, at that lag: Pearson's ``r`` (and ``|r|``), the RMSE after
   removing the mean difference (the offset between the two conventions'
   zeros), and the range ratio ``ptp(ours) / ptp(reference)``.

Where the conventions may differ in sign (the database's shoulder flexion
against our humerus elevation), the reference's sign is matched to ours (the
sign of ``r``) before the RMSE: a flipped convention is not an error of the
identification. The elbow flexion is one angle in both models and is
compared as it is (``r`` near +1 expected).

The humerus elevation (:func:`humerus_elevation_rad`) is the angle of the
upper arm (shoulder to elbow, ``R_ua e_y`` of ``ARM_MODEL.md``) from the
trunk's downward vertical ``-z`` of the base frame: 0 with the arm hanging,
90 deg with it horizontal (the zero pose), 180 deg pointing up. It depends on
``q1..q3`` only.

The database's shoulder angles are relative to the shoulder girdle, not to
the thorax: on the raw UE-ADL markers, with no model, the humerus elevation
from the lab vertical minus their ``Shoulder flexion-extension`` follows their
``Scap_Y`` (the girdle's rotation, large on overhead tasks such as combing
hair), and the humerus direction in the acromion cluster's frame follows
their angle closely. So a second elevation, ``humerus_elevation_girdle``, expresses the same
``R_ua e_y`` in the frame of the arm-side acromion cluster (its rigid motion
from its static-trial layout, in the trunk frame; the trunk's own axes at the
static trial) before taking its angle from ``-z``
(:func:`humerus_elevation_rad` with ``frame``): like with like, where the
thorax-referenced elevation also carries the girdle's rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.markers.rigid import kabsch_frames
from pipeline.core.vocabulary.types import FloatArray

#: Compared angles: name -> (our quantity, the UE-ADL column).
ANGLES = {
    "elbow_flexion": ("q4", "elbow flexion-extension"),
    "humerus_elevation": ("humerus elevation from q1..q3", "Shoulder flexion-extension"),
    "humerus_elevation_girdle": ("humerus elevation from q1..q3 in the arm-side acromion cluster's frame",
                                 "Shoulder flexion-extension"),
}
#: Columns of :func:`summarise`'s table.
SUMMARY_COLUMNS = ("angle", "task", "n", "abs_r_median", "abs_r_min", "rmse_deg_median", "rmse_deg_max",
                   "range_ratio_median", "range_ratio_min", "range_ratio_max", "lag_s_median")


def humerus_elevation_rad(q_rad: FloatArray, frame: FloatArray | None = None) -> FloatArray:
    """Angle of the humerus from the trunk's (or another frame's) downward vertical.

    Parameters
    ----------
    q_rad : array, shape (n, 7) or (7,)
        Joint angles (only q1..q3 matter).
    frame : array, shape (n, 3, 3), optional
        Rotation of the frame to measure in, relative to the base (trunk)
        frame, per frame (e.g. the acromion cluster's, :func:`girdle_rotations`);
        NaN where unknown (the direction is then interpolated over the gap).

    Returns
    -------
    array, shape (n,)
        ``arccos(-u_z)`` (rad) with ``u`` the unit shoulder-to-elbow direction in
        the base frame (or ``frame^T u``), in [0, pi].
    """
    pose = forward_kinematics(q_rad, ArmGeometry(l_ua_mm=1.0, l_fa_mm=1.0, l_hand_mm=1.0))
    u = pose.frames[:, 0, :, 1]  # the upper arm's local y (along the humerus) in the base frame
    if frame is not None:
        u = fill_gaps(np.einsum("nji,nj->ni", frame, u))
    return np.arccos(np.clip(-u[:, 2], -1.0, 1.0))


def girdle_rotations(cluster_trunk_mm: FloatArray, static_layout_mm: FloatArray) -> FloatArray:
    """The acromion cluster's rotation from its static layout, per frame (trunk frame).

    Parameters
    ----------
    cluster_trunk_mm : array, shape (n, k, 3)
        The cluster's markers in the trunk frame, NaN where missing.
    static_layout_mm : array, shape (k, 3)
        The same markers in the trunk frame in the static trial.

    Returns
    -------
    array, shape (n, 3, 3)
        Rotations (identity at the static pose); NaN with fewer than three markers.
    """
    return kabsch_frames(cluster_trunk_mm, static_layout_mm)[0]


def lowpass(x: FloatArray, rate_hz: float, cutoff_hz: float, order: int = 4) -> FloatArray:
    """Zero-phase Butterworth low-pass along axis 0 (as the database filters its angles).

    Parameters
    ----------
    x : array, shape (n, ...)
    rate_hz, cutoff_hz : float
        Sampling rate and cut-off; ``cutoff_hz <= 0`` returns ``x`` unchanged.
    order : int
        Order of the filter (applied forward and backward).
    """
    x = np.asarray(x, dtype=float)
    if cutoff_hz <= 0:
        return x
    if cutoff_hz >= 0.5 * rate_hz:
        raise ValueError(f"low-pass cut-off {cutoff_hz} Hz is not below the Nyquist frequency of {rate_hz} Hz")
    sos = butter(order, cutoff_hz, fs=rate_hz, output="sos")
    # sosfiltfilt pads by 3 * (2 * sections + 1) samples; a shorter signal is filtered without padding.
    padlen = min(3 * (2 * len(sos) + 1), x.shape[0] - 1)
    return sosfiltfilt(sos, x, axis=0, padlen=padlen)


def resample(x: FloatArray, from_hz: float, to_hz: float) -> FloatArray:
    """Linear resampling of a uniformly sampled signal (n,) onto another rate, same start time."""
    x = np.asarray(x, dtype=float)
    if from_hz == to_hz:
        return x
    duration = (len(x) - 1) / from_hz
    t = np.arange(int(np.floor(duration * to_hz + 1e-9)) + 1) / to_hz
    return np.interp(t, np.arange(len(x)) / from_hz, x)


def fill_gaps(x: FloatArray) -> FloatArray:
    """Linear interpolation over NaN samples along axis 0 (edges held); all-NaN columns stay NaN."""
    x = np.array(x, dtype=float)
    flat = x.reshape(x.shape[0], -1)
    idx = np.arange(x.shape[0])
    for j in range(flat.shape[1]):
        ok = np.isfinite(flat[:, j])
        if ok.any() and not ok.all():
            flat[:, j] = np.interp(idx, idx[ok], flat[ok, j])
    return flat.reshape(x.shape)


def point_speed(points_mm: FloatArray, rate_hz: float, cutoff_hz: float = 10.0) -> FloatArray:
    """Speed (mm/s) of a marker, shape (n,), from positions (n, 3): gaps bridged, low-passed, central differences."""
    p = lowpass(fill_gaps(points_mm), rate_hz, cutoff_hz)
    return np.linalg.norm(np.gradient(p, 1.0 / rate_hz, axis=0), axis=1)


def lagged_correlation(ours: FloatArray, reference: FloatArray, lags: np.ndarray) -> FloatArray:
    """Pearson correlation of ``reference`` with the window of ``ours`` starting at each lag.

    Parameters
    ----------
    ours : array, shape (N,)
    reference : array, shape (n,), n <= N
    lags : array of int, shape (L,)
        Window starts, each in ``[0, N - n]``.

    Returns
    -------
    r : array, shape (L,)
        ``corr(ours[lag : lag + n], reference)``; NaN where either is constant.
    """
    ours, reference = np.asarray(ours, dtype=float), np.asarray(reference, dtype=float)
    lags = np.asarray(lags, dtype=np.int64)
    n = len(reference)
    if n < 2 or len(ours) < n or lags.size == 0 or lags.min() < 0 or lags.max() > len(ours) - n:
        raise ValueError(f"lags {lags.min() if lags.size else None}..{lags.max() if lags.size else None} "
                         f"do not fit a reference of {n} samples in a signal of {len(ours)}")
    windows = np.lib.stride_tricks.sliding_window_view(ours, n)[lags]
    w = windows - windows.mean(axis=1, keepdims=True)
    ref = reference - reference.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        return (w @ ref) / np.sqrt((w * w).sum(axis=1) * (ref @ ref))


def speed_alignment(our_speed: FloatArray, reference_speed: FloatArray) -> int | None:
    """The start (frame of ``our_speed``) at which the reference's speed profile fits best; None if it cannot fit."""
    n = len(reference_speed)
    if n < 2 or len(our_speed) < n or not np.all(np.isfinite(our_speed)):
        return None
    r = lagged_correlation(our_speed, reference_speed, np.arange(len(our_speed) - n + 1))
    return int(np.nanargmax(r)) if np.isfinite(r).any() else None


@dataclass(frozen=True)
class LagFit:
    """The best-lag comparison of one angle of one trial.

    Attributes
    ----------
    lag : int
        Frame of ours where the reference starts.
    r : float
        Pearson correlation at that lag (its sign says whether the conventions agree).
    rmse_deg : float
        RMS difference after removing the mean difference (the reference's sign matched to ours).
    range_ratio : float
        ``ptp(ours window) / ptp(reference)``.
    """

    lag: int
    r: float
    rmse_deg: float
    range_ratio: float


def best_lag_fit(ours_deg: FloatArray, reference_deg: FloatArray, lags: np.ndarray) -> LagFit:
    """The lag of largest ``|r|`` among ``lags`` and the metrics there (see :class:`LagFit`).

    Parameters
    ----------
    ours_deg : array, shape (N,)
    reference_deg : array, shape (n,), on the same sampling grid, n <= N
    lags : array of int, shape (L,)
        Candidate starts, each in ``[0, N - n]``.
    """
    lags = np.asarray(lags, dtype=np.int64)
    r = lagged_correlation(ours_deg, reference_deg, lags)
    i = int(np.nanargmax(np.abs(r))) if np.isfinite(r).any() else 0
    lag, n = int(lags[i]), len(reference_deg)
    window = np.asarray(ours_deg, dtype=float)[lag: lag + n]
    reference = np.asarray(reference_deg, dtype=float) * (-1.0 if r[i] < 0 else 1.0)
    diff = window - reference
    rmse = float(np.sqrt(np.mean((diff - diff.mean()) ** 2)))
    ptp_ref = float(np.ptp(reference))
    return LagFit(lag=lag, r=float(r[i]), rmse_deg=rmse,
                  range_ratio=float(np.ptp(window) / ptp_ref) if ptp_ref > 0 else float("nan"))


def lag_window(n_ours: int, n_reference: int, nominal: int | None, max_lag: int) -> np.ndarray:
    """Candidate lags: ``nominal +- max_lag`` (every lag if ``nominal`` is None), clipped to full overlap."""
    last = n_ours - n_reference
    if last < 0:
        return np.empty(0, dtype=np.int64)
    if nominal is None:
        return np.arange(last + 1)
    return np.arange(max(0, nominal - max_lag), min(last, nominal + max_lag) + 1)


def summarise(trials: pd.DataFrame) -> pd.DataFrame:
    """Per angle and task (and ``all`` tasks), the trials' metrics: ``|r|`` median and min, RMSE median and max,
    range ratio median, min and max, median lag from the nominal (s).

    ``trials`` has one row per compared trial and angle with columns ``angle``,
    ``task``, ``abs_r``, ``rmse_deg``, ``range_ratio``, ``lag_s``; rows with a
    NaN ``abs_r`` (not compared) are left out.
    """
    rows = []
    done = trials.dropna(subset=["abs_r"])
    for angle in ANGLES:
        of_angle = done[done["angle"] == angle]
        groups = [(str(task), g) for task, g in of_angle.groupby("task", sort=True)] + [("all", of_angle)]
        for task, g in groups:
            if g.empty:
                continue
            rows.append({
                "angle": angle, "task": task, "n": len(g),
                "abs_r_median": float(g["abs_r"].median()), "abs_r_min": float(g["abs_r"].min()),
                "rmse_deg_median": float(g["rmse_deg"].median()), "rmse_deg_max": float(g["rmse_deg"].max()),
                "range_ratio_median": float(g["range_ratio"].median()),
                "range_ratio_min": float(g["range_ratio"].min()), "range_ratio_max": float(g["range_ratio"].max()),
                "lag_s_median": float(g["lag_s"].median()),
            })
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def markdown_table(summary: pd.DataFrame, task_labels: dict[str, str] | None = None) -> str:
    """The summary as a Markdown table (``task_labels`` maps a task id to its name)."""
    labels = task_labels or {}
    head = ("| angle | task | trials | \\|r\\| median | \\|r\\| min | RMSE median (deg) | RMSE max (deg) "
            "| range ratio median [min, max] | lag from nominal, median (s) |")
    lines = [head, "|" + "---|" * 9]
    for row in summary.itertuples(index=False):
        task = row.task if row.task == "all" else f"{row.task} {labels.get(row.task, '')}".strip()
        lines.append(
            f"| {row.angle} | {task} | {row.n} | {row.abs_r_median:.4f} | {row.abs_r_min:.4f} | "
            f"{row.rmse_deg_median:.2f} | {row.rmse_deg_max:.2f} | {row.range_ratio_median:.2f} "
            f"[{row.range_ratio_min:.2f}, {row.range_ratio_max:.2f}] | {row.lag_s_median:+.2f} |"
        )
    return "\n".join(lines)
