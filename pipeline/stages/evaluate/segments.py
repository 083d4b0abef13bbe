"""Point-to-point segments of a human joint trajectory (the targets of the evaluation).

A planner generates a motion between two poses; to ask "is it human-like?" it
is compared with a human movement between the same two poses. A daily-living
trial holds several movements (reach, hold, manipulate, return), so the
evaluation cuts out the first point-to-point movement: from the motion onset
to the first stop.

**The rule** (``mode="first_stop"``). With ``v(t) = ||q'(t)||_2`` the
joint-speed norm (rad/s; ``q'`` by central differences, :func:`numpy.gradient`,
of the angles low-pass filtered at ``lowpass_hz``: a zero-phase 2nd-order
Butterworth, :func:`scipy.signal.filtfilt`, the usual treatment of kinematic
data; identified angles carry a speed noise floor of a few percent of a
reach's peak speed, which would otherwise decide where a 5 % threshold is
crossed) and ``v_peak = max_t v``:

* **the movement**: the first peak of ``v`` that reaches ``peak_frac *
  v_peak`` and stands out by ``dip_prominence * v_peak``
  (:func:`scipy.signal.find_peaks`); the global maximum if no interior peak
  qualifies. Requiring a substantial peak keeps a blip from being taken for
  the movement: on identified angles the first frames can carry the filter's
  start-up transient, and a recording may start with a small adjustment;
* **onset** ``i0``: the first frame of the rise into that peak above
  ``onset_frac * v_peak`` (the frame after the last one at or below it; frame
  0 if the speed never is that low before the peak);
* **stop**: the earliest, after the peak, of

  (a) a *hold*: the first frame ``i`` from which ``v < stop_frac * v_peak``
      for at least ``min_hold_s`` (a hold cut short by the end of the recording
      also counts); the segment ends at that frame, the first at rest;
  (b) a *dip*: the first local minimum of ``v`` after the peak whose
      prominence (the depth of the valley below the lower of its two
      neighbouring peaks) is at least ``dip_prominence * v_peak``: two
      sub-movements that blend without a stop (reach straight into transport),
      or a pause shorter than ``min_hold_s``; the segment ends at the bottom
      of the valley (the first frame of a flat one);

* if neither exists (the arm never comes to rest and never dips) the trial has
  no point-to-point segment: :class:`ValueError`.

``mode="whole"`` takes the whole trial (first to last frame). Either way a
segment shorter than ``min_duration_s`` is a :class:`ValueError` that names
the reason. The prominence thresholds make the rule robust to the small
speed ripple of identified (noisy) joint angles; the defaults are the usual
kinematic ones (5 % onset and stop).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, filtfilt, find_peaks

from pipeline.core.vocabulary.types import FloatArray

#: Segment modes: the first point-to-point movement, or the whole trial.
SEGMENT_MODES = ("first_stop", "whole")


@dataclass(frozen=True)
class Segment:
    """Frames ``first..last`` (inclusive) of a trial.

    Attributes
    ----------
    first, last : int
        First and last frame of the segment (indices into the trial's samples).
    start_s, end_s : float
        Their times (s).
    end_rule : str
        How the end was found: ``hold``, ``dip`` or ``whole``.
    """

    first: int
    last: int
    start_s: float
    end_s: float
    end_rule: str

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def frames(self) -> slice:
        """The segment's samples, ``q[segment.frames]``."""
        return slice(self.first, self.last + 1)


def joint_speed_norm(time_s: FloatArray, q: FloatArray) -> FloatArray:
    """``||q'(t)||_2`` over the 7 joints by central differences, shape (n,) (or (k, n)), rad/s.

    Parameters
    ----------
    time_s : array, shape (n,)
        Sample times (s), strictly increasing.
    q : array, shape (n, 7), or (k, n, 7) for k motions on the same times
        Joint angles (rad).
    """
    return np.linalg.norm(np.gradient(np.asarray(q, dtype=float), np.asarray(time_s, dtype=float), axis=-2), axis=-1)


def _first_hold(below: np.ndarray, time_s: FloatArray, start: int, min_hold_s: float) -> int | None:
    """First frame ``i >= start`` opening a run of ``below`` lasting ``min_hold_s`` (or reaching the end)."""
    n = below.size
    i = start
    while i < n:
        if not below[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and below[j + 1]:
            j += 1
        if j == n - 1 or time_s[j + 1] - time_s[i] >= min_hold_s:  # the run spans [t_i, t_{j+1})
            return i
        i = j + 1
    return None


def _lowpass(time_s: FloatArray, q: FloatArray, cutoff_hz: float | None) -> FloatArray:
    """``q`` (n, 7) through a zero-phase 2nd-order Butterworth low-pass at ``cutoff_hz``.

    Returned unchanged if ``cutoff_hz`` is None, at or above the Nyquist
    frequency, or the trial is shorter than the filter's padding.
    """
    if cutoff_hz is None:
        return q
    fs_hz = (time_s.size - 1) / float(time_s[-1] - time_s[0])
    if cutoff_hz >= fs_hz / 2 or q.shape[0] <= 9:  # at or above Nyquist, or shorter than filtfilt's padding
        return q
    b, a = _butterworth(2, cutoff_hz / (fs_hz / 2))
    return filtfilt(b, a, q, axis=0)


@functools.lru_cache(maxsize=64)
def _butterworth(order: int, wn: float) -> tuple[FloatArray, FloatArray]:
    """:func:`scipy.signal.butter` coefficients ``(b, a)``, designed once per order and normalised cut-off
    (trials of one dataset share their rate)."""
    b, a = butter(order, wn)
    return b, a


def find_segment(
    time_s: FloatArray,
    q: FloatArray,
    *,
    mode: str = "first_stop",
    onset_frac: float = 0.05,
    stop_frac: float = 0.05,
    min_hold_s: float = 0.1,
    dip_prominence: float = 0.2,
    min_duration_s: float = 0.2,
    peak_frac: float = 0.3,
    lowpass_hz: float | None = 6.0,
) -> Segment:
    """The first point-to-point movement of a trial, or the whole trial (module docstring).

    Parameters
    ----------
    time_s : array, shape (n,)
        Sample times (s), strictly increasing.
    q : array, shape (n, 7)
        Joint angles (rad).
    mode : str
        ``first_stop`` or ``whole``.
    onset_frac, stop_frac : float
        Onset and stop thresholds, fractions of the peak joint-speed norm.
    min_hold_s : float
        How long the speed must stay below the stop threshold (s).
    dip_prominence : float
        Prominence of a speed valley that ends the movement, fraction of the peak speed.
    min_duration_s : float
        Shortest admissible segment (s).
    peak_frac : float
        Height of the movement's speed peak, fraction of the peak speed.
    lowpass_hz : float or None
        Cut-off of the low-pass filter applied before the speed is taken (None: none).
        The segment's bounds come from the filtered speed; the segment itself is ``q`` unfiltered.

    Returns
    -------
    Segment

    Raises
    ------
    ValueError
        Bad input, no motion, no stop, or a segment shorter than ``min_duration_s``.
    """
    t = np.asarray(time_s, dtype=float)
    q = np.asarray(q, dtype=float)
    if mode not in SEGMENT_MODES:
        raise ValueError(f"segment mode must be one of {SEGMENT_MODES}, got {mode!r}")
    if t.ndim != 1 or q.shape != (t.size, 7):
        raise ValueError(f"expected time_s (n,) and q (n, 7), got {t.shape} and {q.shape}")
    if t.size < 3 or np.any(np.diff(t) <= 0) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise ValueError("time_s must be finite and strictly increasing with at least 3 samples, q finite")
    if not (0 < onset_frac < 1 and 0 < stop_frac < 1 and 0 < peak_frac <= 1):
        raise ValueError(f"onset_frac and stop_frac must lie in (0, 1) and peak_frac in (0, 1], got {onset_frac}, "
                         f"{stop_frac}, {peak_frac}")
    if mode == "whole":
        seg = Segment(0, t.size - 1, float(t[0]), float(t[-1]), "whole")
    else:
        v = joint_speed_norm(t, _lowpass(t, q, lowpass_hz))
        v_peak = float(v.max())
        if not v_peak > 0:
            raise ValueError("no motion: the joint-speed norm is zero throughout")
        peaks, _ = find_peaks(v, height=peak_frac * v_peak, prominence=dip_prominence * v_peak)
        i_peak = int(peaks[0]) if peaks.size else int(np.argmax(v))
        quiet = np.flatnonzero(v[:i_peak] <= onset_frac * v_peak)
        i0 = int(quiet[-1]) + 1 if quiet.size else 0
        ends: list[tuple[int, str]] = []
        hold = _first_hold(v < stop_frac * v_peak, t, i_peak + 1, min_hold_s)
        if hold is not None:
            ends.append((hold, "hold"))
        valleys, props = find_peaks(-v, prominence=dip_prominence * v_peak, plateau_size=1)
        first_frames = props["left_edges"][valleys > i_peak]  # a flat valley (a pause) ends at its first frame
        if first_frames.size:
            ends.append((int(first_frames[0]), "dip"))
        if not ends:
            raise ValueError("no stop: the speed never falls below the stop threshold and never dips")
        i1, rule = min(ends)
        seg = Segment(i0, i1, float(t[i0]), float(t[i1]), rule)
    if seg.duration_s < min_duration_s:
        raise ValueError(f"segment too short: {seg.duration_s:.3f} s < {min_duration_s} s "
                         f"(frames {seg.first}-{seg.last}, end by {seg.end_rule})")
    return seg
