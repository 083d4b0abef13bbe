"""One subject's trials as stacked chest-frame marker arrays (shared by calibrate and identify)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .chest_frame import ChestFrameSettings, arm_in_chest_frame
from .core.arm import FloatArray
from .core.errors import DataError
from .core.markers import CHEST_LAYOUT_MM, CHEST_MARKER_NAMES, MarkerModel
from .core.rawdata import read_subject_trials

TrialKey = tuple[int, int, int]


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
    """

    subject: int
    keys: list[TrialKey]
    time_s: list[FloatArray]
    markers_mm: FloatArray
    offsets: np.ndarray
    chest_ok: np.ndarray
    chest_interpolated: np.ndarray
    chest_outliers: np.ndarray

    @property
    def n_trials(self) -> int:
        return len(self.keys)

    def trial(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))


def check_marker_names(manifest: dict[str, Any], model: MarkerModel, where: Path) -> None:
    """The dataset's marker names must be the model's arm markers and the chest plate's."""
    arm = tuple(manifest.get("arm_markers", ()))
    chest = tuple(manifest.get("chest_markers", ()))
    marker_set = manifest.get("marker_model", "rigid_support")
    if marker_set != "rigid_support":
        raise DataError(
            f"{where}: the dataset's marker set is {marker_set!r}, for which no marker model is plugged in yet; "
            "calibrate and identify support the Phase-Space rigid-support model (rigid_support)"
        )
    if arm != tuple(model.marker_names):
        raise DataError(f"{where}: arm_markers {list(arm)} are not the marker model's {list(model.marker_names)}")
    if chest != CHEST_MARKER_NAMES:
        raise DataError(f"{where}: chest_markers {list(chest)} are not the chest plate's {list(CHEST_MARKER_NAMES)}")


def load_subject(
    raw_dir: Path,
    subject: int,
    tasks: tuple[int, ...] | list[int],
    arm_names: tuple[str, ...],
    chest: ChestFrameSettings,
) -> SubjectMarkers:
    """Read one subject's trials and express the arm markers in the chest-plate frame.

    Raises
    ------
    DataError
        If the subject has no trial among ``tasks``.
    """
    trials = read_subject_trials(raw_dir, subject, list(tasks))
    if not trials:
        raise DataError(f"{raw_dir}: subject {subject} has no trial among tasks {list(tasks)}")
    arms, oks, bridged, outliers = [], [], [], []
    for trial in trials:
        arm, fit = arm_in_chest_frame(
            trial.select(arm_names), trial.select(CHEST_MARKER_NAMES), CHEST_LAYOUT_MM,
            outlier_mm=chest.outlier_mm, smooth_frames=chest.smooth_frames, max_gap_frames=chest.max_gap_frames,
        )
        arms.append(arm)
        oks.append(fit.ok)
        bridged.append(fit.interpolated)
        outliers.append(fit.n_outliers)
    lengths = [len(a) for a in arms]
    return SubjectMarkers(
        subject=subject,
        keys=[t.key for t in trials],
        time_s=[t.time_s for t in trials],
        markers_mm=np.concatenate(arms),
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        chest_ok=np.concatenate(oks),
        chest_interpolated=np.concatenate(bridged),
        chest_outliers=np.array(outliers, dtype=np.int64),
    )
