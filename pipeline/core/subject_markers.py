"""Reading one subject's trials as stacked chest-frame marker arrays (shared by calibrate and identify)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config.chest import ChestFrameConfig
from pipeline.core.chest_frame import arm_in_chest_frame
from pipeline.core.cluster_model import MARKER_SETS, cluster_model_from_static
from pipeline.core.errors import DataError
from pipeline.core.io import read_table
from pipeline.core.markers import CHEST_MARKER_NAMES, RigidSupportMarkerModel
from pipeline.core.trials import SubjectMarkers
from pipeline.core.artifacts.raw import MANIFEST, STATIC_FILE, read_subject_trials, trials_from_table

def marker_model_for(manifest: dict[str, Any], raw_dir: Path, subject: int, hand_length_mm: float) -> RigidSupportMarkerModel:
    """The marker model of one subject for the dataset's marker set.

    ``rigid_support`` (Phase Space supports, synthetic data) is the same for
    every subject; a cluster set (recorded data) is built from the subject's
    static trial (:func:`pipeline.core.cluster_model.cluster_model_from_static`).
    """
    marker_set = manifest.get("marker_model", "rigid_support")
    if marker_set == "rigid_support":
        return RigidSupportMarkerModel(hand_length_mm=hand_length_mm)
    if marker_set not in MARKER_SETS:
        raise DataError(f"{raw_dir / MANIFEST}: no marker model for the marker set {marker_set!r}")
    path = raw_dir / STATIC_FILE
    table = read_table(path, filters=[("subject", "=", subject)], producer="synth")
    trials = trials_from_table(table, tuple(manifest["static_markers"]), where=str(path))
    if not trials:
        raise DataError(f"{path}: no static trial for subject {subject}")
    static = {n: np.nanmean(trials[0].markers_mm[:, i], axis=0) for i, n in enumerate(trials[0].marker_names)}
    try:
        return cluster_model_from_static(static, MARKER_SETS[marker_set], hand_length_mm=hand_length_mm)
    except DataError as exc:
        raise DataError(f"{path}, subject {subject}: {exc}") from exc


def check_marker_names(manifest: dict[str, Any], where: Path) -> None:
    """The dataset's marker set must have a marker model, and its markers must be there."""
    marker_set = manifest.get("marker_model", "rigid_support")
    arm = tuple(manifest.get("arm_markers", ()))
    chest = tuple(manifest.get("chest_markers", ()))
    if marker_set == "rigid_support":
        expected_arm, expected_ref = RigidSupportMarkerModel().marker_names, CHEST_MARKER_NAMES
    elif marker_set in MARKER_SETS:
        expected_arm, expected_ref = MARKER_SETS[marker_set].arm_markers, MARKER_SETS[marker_set].trunk_markers
    else:
        raise DataError(
            f"{where}: the dataset's marker set is {marker_set!r}, for which no marker model is plugged in; "
            f"known sets: rigid_support, {', '.join(MARKER_SETS)}"
        )
    missing_arm = [n for n in expected_arm if n not in arm]
    if missing_arm or (marker_set == "rigid_support" and arm != tuple(expected_arm)):
        raise DataError(f"{where}: arm_markers {list(arm)} are not the marker model's {list(expected_arm)}")
    if chest != tuple(expected_ref):
        raise DataError(f"{where}: chest_markers {list(chest)} are not the trunk reference's {list(expected_ref)}")


def load_subject(
    raw_dir: Path,
    subject: int,
    tasks: tuple[int, ...] | list[int],
    model: RigidSupportMarkerModel,
    chest: ChestFrameConfig,
) -> SubjectMarkers:
    """Read one subject's trials and express the model's arm markers in its trunk reference frame
    (the chest plate, or the trunk markers of a cluster set).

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
            trial.select(model.marker_names), trial.select(model.reference_names), model.reference_layout_mm,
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
