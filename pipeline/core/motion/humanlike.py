"""Human-likeness figures of a joint trajectory: jerk, smoothness, bell-shaped speeds.

All functions take a trajectory sampled at evenly spaced times ``time_s``
(shape (n,)) on ``[0, T]``, with its joint speeds ``v`` and jerk ``j``
(shape (n, 7), rad/s and rad/s^3), from the analytic derivatives of the
trajectory model (or finite differences for a waypoint baseline).

* **Paper's jerk norm** (``jerk_norm_rad``). The paper reports "the norm of
  the trajectories jerk ... lower than 5e-7 rad (7.92e-8 +- 8.53e-8 rad)"
  without its time base; a value in rad is what the third finite difference
  of a sampled trajectory has. We define it as the time average of
  ``||Delta^3 q||_2 = ||q'''(t)||_2 dt_ref^3`` over the motion, with
  ``dt_ref = 1 ms`` (a 1 kHz controller). Other time bases scale it by
  ``(dt / 1 ms)^3``.
* **Integrated squared jerk** ``int ||q'''||^2 dt`` (rad^2/s^5).
* **Dimensionless jerk** (Hogan and Sternad 2009, speed-based):
  ``DJ = T^3 / v_peak^2 int ||q'''||^2 dt`` with ``v_peak = max ||q'||``;
  also ``LDLJ = -ln DJ`` (larger is smoother).
* **SPARC** (Balasubramanian et al. 2015): the spectral arc length of the
  speed profile ``||q'(t)||``: zero-padded FFT (4 levels), magnitude
  normalised by its peak, cut at 10 Hz then adaptively where it drops below
  0.05; ``-sum sqrt((df / f_c)^2 + dM^2)`` (closer to 0 is smoother; a
  minimum-jerk profile gives about -1.4).
* **Bell shape**: the number of peaks of each joint's ``|q_j'|``
  (:func:`scipy.signal.find_peaks`, prominence above 10 % of the joint's
  peak speed; 1 = a single bell, 2 = e.g. the elbow opening then closing),
  and the R^2 of the best-scaled minimum-jerk speed profile
  ``30 u^2 (1 - u)^2`` fitted to each joint's speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from pipeline.core.vocabulary.types import FloatArray

#: Time base of the paper-style jerk norm (s).
JERK_TIME_BASE_S = 1e-3


@dataclass(frozen=True)
class HumanLikeness:
    """Figures of one trajectory (see the module docstring for definitions and units)."""

    jerk_norm_rad: float
    jerk_integral_rad2_s5: float
    dimensionless_jerk: float
    log_dimensionless_jerk: float
    sparc: float
    speed_peaks: list[int]  # per joint
    min_jerk_r2: list[float]  # per joint
    speed_min_jerk_r2: float  # of the speed norm ||q'||


def sparc(speed: FloatArray, fs_hz: float, *, pad_level: int = 4, fc_hz: float = 10.0,
          amp_threshold: float = 0.05) -> float:
    """Spectral arc length of a speed profile (Balasubramanian et al. 2015).

    Parameters
    ----------
    speed : array, shape (n,)
        Speed samples (any unit; the result is dimensionless).
    fs_hz : float
        Sampling rate.
    """
    return float(sparc_batch(np.asarray(speed, dtype=float)[None], fs_hz, pad_level=pad_level, fc_hz=fc_hz,
                             amp_threshold=amp_threshold)[0])


def sparc_batch(speed: FloatArray, fs_hz: float, *, pad_level: int = 4, fc_hz: float = 10.0,
                amp_threshold: float = 0.05) -> FloatArray:
    """:func:`sparc` of ``k`` speed profiles on the same sampling.

    One FFT call for all profiles; only the adaptive cut-off, which differs per profile, is a loop.

    Parameters
    ----------
    speed : array, shape (k, n)
        Speed profiles (any unit: SPARC is scale-free), sampled at ``fs_hz``.
    fs_hz : float
        Sampling rate (Hz).
    pad_level : int
        The FFT runs on ``2 ** (ceil(log2 n) + pad_level)`` points (zero padding).
    fc_hz : float
        Highest frequency of the arc (Hz).
    amp_threshold : float
        The arc runs from the first to the last frequency up to ``fc_hz`` whose normalised
        magnitude is at least this (the adaptive cut-off).

    Returns
    -------
    array, shape (k,)
        SPARC of each profile (dimensionless; 0 for a profile that never moves or whose arc has one point).
    """
    speed = np.asarray(speed, dtype=float)
    out = np.zeros(speed.shape[0])
    moving = np.flatnonzero(np.any(speed > 0, axis=1))
    if moving.size == 0:
        return out
    nfft = int(2 ** (np.ceil(np.log2(speed.shape[1])) + pad_level))
    freq = np.arange(nfft) * fs_hz / nfft
    keep = freq <= fc_hz
    mag = np.abs(np.fft.fft(speed[moving], nfft, axis=1))
    mag = (mag / mag.max(axis=1, keepdims=True))[:, keep]
    f_keep = freq[keep]
    for row, i in zip(mag, moving, strict=True):
        above = np.flatnonzero(row >= amp_threshold)
        f_sel, m_sel = f_keep[above[0] : above[-1] + 1], row[above[0] : above[-1] + 1]
        if f_sel.size < 2:
            continue
        df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
        out[i] = -np.sum(np.sqrt(df**2 + np.diff(m_sel) ** 2))
    return out


def minimum_jerk_speed(u: FloatArray) -> FloatArray:
    """Shape of the minimum-jerk speed profile on normalised time, ``30 u^2 (1 - u)^2``."""
    return 30.0 * u**2 * (1.0 - u) ** 2


def _r2_scaled(y: FloatArray, b: FloatArray) -> float:
    """R^2 of the least-squares fit ``y ~ c b`` (free scale, no offset)."""
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot <= 1e-300:
        return float("nan")
    c = float(y @ b / (b @ b))
    return 1.0 - float(np.sum((y - c * b) ** 2)) / ss_tot


def speed_peak_counts(v: FloatArray, *, prominence: float = 0.1) -> list[int]:
    """Peaks of each joint's ``|speed|`` with prominence above ``prominence`` x its maximum."""
    counts = []
    for col in np.abs(np.asarray(v, dtype=float)).T:
        top = col.max()
        if top <= 0:
            counts.append(0)
            continue
        # Pad with zeros so a peak at either end (motion starting at speed) still counts.
        padded = np.concatenate([[0.0], col, [0.0]])
        peaks, _ = find_peaks(padded, prominence=prominence * top)
        counts.append(int(peaks.size))
    return counts


def jerk_figures(time_s: FloatArray, speed: FloatArray, jerk: FloatArray) -> tuple[float, float, float, float]:
    """``(jerk_norm_rad, jerk_integral_rad2_s5, dimensionless_jerk, log_dimensionless_jerk)`` (module docstring).

    Parameters
    ----------
    time_s : array, shape (n,)
        Sample times on [0, T] (s).
    speed : array, shape (n,)
        Joint-speed norm ``||q'||`` (rad/s).
    jerk : array, shape (n, 7)
        Joint jerk (rad/s^3).
    """
    figures = jerk_figures_batch(time_s, np.asarray(speed, dtype=float)[None], np.asarray(jerk, dtype=float)[None])
    jerk_norm, integral, dj, ldlj = (float(f[0]) for f in figures)
    return jerk_norm, integral, dj, ldlj


def jerk_figures_batch(time_s: FloatArray, speed: FloatArray,
                       jerk: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`jerk_figures` of ``k`` motions on the same times: ``speed`` (k, n) rad/s, ``jerk`` (k, n, 7)
    rad/s^3 -> four arrays (k,); ``dimensionless_jerk`` and its log are NaN for a motion that does not move."""
    t = np.asarray(time_s, dtype=float)
    T = float(t[-1] - t[0])
    jn = np.linalg.norm(jerk, axis=-1)
    integral = np.trapezoid(jn**2, t, axis=-1)
    v_peak = np.max(speed, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        dj = np.where(v_peak > 0, T**3 / np.where(v_peak > 0, v_peak, 1.0) ** 2 * integral, np.nan)
        ldlj = np.where(dj > 0, -np.log(np.where(dj > 0, dj, 1.0)), np.nan)
    return np.trapezoid(jn, t, axis=-1) / T * JERK_TIME_BASE_S**3, integral, dj, ldlj


def human_likeness(time_s: FloatArray, v: FloatArray, jerk: FloatArray) -> HumanLikeness:
    """Every figure of the module docstring for one sampled trajectory.

    Parameters
    ----------
    time_s : array, shape (n,)
        Evenly spaced sample times on [0, T] (s).
    v : array, shape (n, 7)
        Joint speeds (rad/s).
    jerk : array, shape (n, 7)
        Joint jerk (rad/s^3).
    """
    t = np.asarray(time_s, dtype=float)
    T = float(t[-1] - t[0])
    speed = np.linalg.norm(v, axis=1)
    jerk_norm, integral, dj, ldlj = jerk_figures(t, speed, jerk)
    u = (t - t[0]) / T
    bell = minimum_jerk_speed(u)
    return HumanLikeness(
        jerk_norm_rad=jerk_norm,
        jerk_integral_rad2_s5=integral,
        dimensionless_jerk=dj,
        log_dimensionless_jerk=ldlj,
        sparc=sparc(speed, (t.size - 1) / T),
        speed_peaks=speed_peak_counts(v),
        min_jerk_r2=[_r2_scaled(col, bell) for col in np.asarray(v).T],
        speed_min_jerk_r2=_r2_scaled(speed, bell),
    )


def finite_difference_derivatives(time_s: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Speed and jerk of a sampled trajectory by repeated central differences (np.gradient).

    For waypoint trajectories (the baseline) that have no analytic derivatives. ``q`` (n, 7) rad at
    ``time_s`` (n,) s, or (k, n, 7) for k motions on the same times; ``v`` and ``j`` have its shape.
    """
    v = np.gradient(q, time_s, axis=-2)
    a = np.gradient(v, time_s, axis=-2)
    j = np.gradient(a, time_s, axis=-2)
    return v, j
