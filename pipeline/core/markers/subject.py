"""One subject's selected trials as stacked chest-frame marker arrays (what calibrate and identify fit)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.markers.shoulder import BaseMotion
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class SubjectMarkers:
    """All selected trials of one subject, frames stacked.

    Attributes
    ----------
    subject : int
    keys : list of (subject, task, rep)
    time_s : list of arrays, shape (n_frames_i,)
    markers_mm : array, shape (n_frames, m, 3)
        Arm markers in the chest-plate frame, NaN where missing or where the
        frame has no chest fit.
    offsets : array of int, shape (n_trials + 1,)
        Start of each trial in ``markers_mm``.
    chest_ok : array of bool, shape (n_frames,)
        The frame has a chest-plate frame (fitted or interpolated).
    chest_interpolated : array of bool, shape (n_frames,)
        Its chest-plate pose was interpolated across a gap.
    chest_outliers : array of int, shape (n_trials,)
        Chest marker samples dropped as outliers, per trial.
    base_motion : BaseMotion or None
        With a moving shoulder (:mod:`pipeline.core.markers.shoulder`), the
        shoulder cluster's motion in every frame; None: the shoulder is fixed.
    reference_absent : tuple of tuple of str
        Per trial, the trunk reference markers missing in every one of its
        frames (empty: none; an empty tuple for the whole field: not checked).
        Such a trial has no trunk frame (see :func:`absent_reference`).
    """

    subject: int
    keys: list[TrialKey]
    time_s: list[FloatArray]
    markers_mm: FloatArray
    offsets: np.ndarray
    chest_ok: np.ndarray
    chest_interpolated: np.ndarray
    chest_outliers: np.ndarray
    base_motion: BaseMotion | None = None
    reference_absent: tuple[tuple[str, ...], ...] = ()

    @property
    def n_trials(self) -> int:
        """Trials stacked."""
        return len(self.keys)

    def trial(self, i: int) -> slice:
        """The frames of trial ``i`` in :attr:`markers_mm` (and the other per-frame arrays)."""
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))


def absent_reference(reference_mm: FloatArray, names: tuple[str, ...]) -> tuple[str, ...]:
    """The trunk reference markers of one trial that are missing (NaN) in every frame.

    The trunk frame is a rigid fit to the reference's markers at their layout
    (the chest plate's, or the sternum and acromion clusters' static positions);
    a marker absent for the whole trial leaves a fit to the others, which on a
    trunk that is not rigid (the sternum against the acromions) turns the frame
    by degrees, and so every joint angle, with nothing in the data to show it.

    Parameters
    ----------
    reference_mm : array, shape (n_frames, n_reference, 3)
    names : tuple of str
        The ``n_reference`` marker names.
    """
    absent = np.flatnonzero(~np.isfinite(reference_mm).all(axis=-1).any(axis=0))
    return tuple(names[int(j)] for j in absent)
