"""Reading one subject's trials as stacked chest-frame marker arrays (shared by calibrate and identify)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config.chest import ChestFrameConfig
from pipeline.core.artifacts.raw import MANIFEST, STATIC_FILE, read_subject_trials, trials_from_table
from pipeline.core.io.files import read_table
from pipeline.core.markers.chest import arm_in_chest_frame
from pipeline.core.markers.clusters import landmark_centres, static_in_trunk
from pipeline.core.markers.functional_joints import FunctionalCentre, shared_point
from pipeline.core.markers.markerset import MarkerSet
from pipeline.core.markers.models import CHEST_MARKER_NAMES, SUPPORTS, RigidSupportMarkerModel
from pipeline.core.markers.rigid import fast_kabsch_frames
from pipeline.core.markers.shoulder import BaseMotion, track_cluster
from pipeline.core.markers.subject import SubjectMarkers, absent_reference
from pipeline.core.vocabulary.errors import ConfigError, DataError

log = logging.getLogger(__name__)

#: A functional joint centre needs this many frames with both its segments tracked ...
MIN_FUNCTIONAL_FRAMES = 100
#: ... and must lie this close to the landmark estimate (anatomical landmarks are palpated to within a few cm),
#: else the landmark estimate stays.
MAX_FUNCTIONAL_SHIFT_MM = 80.0

#: The marker model of a dataset whose manifest carries no marker set (the generated Phase Space data).
DEFAULT_MARKER_MODEL = "rigid_support"


def manifest_markerset(manifest: dict[str, Any], where: Path) -> MarkerSet | None:
    """The marker set a recorded dataset's manifest carries (``marker_set``), or None (generated data)."""
    if "marker_set" not in manifest:
        return None
    try:
        return MarkerSet.from_dict(manifest["marker_set"], str(where))
    except ConfigError as exc:
        raise DataError(f"{exc} (the dataset's marker set; rerun +stage=synth)") from exc


def marker_model_for(manifest: dict[str, Any], raw_dir: Path, subject: int, hand_length_mm: float,
                     chest: ChestFrameConfig | None = None) -> RigidSupportMarkerModel:
    """The marker model of one subject for the dataset's marker set.

    Generated data (no ``marker_set`` in the manifest) use the Phase Space
    supports (:class:`~pipeline.core.markers.models.RigidSupportMarkerModel`), the
    same for every subject. A recorded dataset's manifest carries its marker
    set (:mod:`pipeline.core.markers.markerset`): a ``rigid_support`` set gives the
    same model for every subject, a ``cluster`` set one built from the
    subject's static trial (:func:`pipeline.core.markers.clusters.cluster_model_from_static`),
    with ``model.functional_joints`` its shoulder, elbow and wrist centres moved to
    where the subject's recorded trials show them (:func:`functional_centres`;
    every trial of the raw dataset, so the model does not depend on the
    stage's selection). ``chest``: the trunk frame's options (default
    :class:`~pipeline.config.chest.ChestFrameConfig`).
    """
    mset = manifest_markerset(manifest, raw_dir / MANIFEST)
    if mset is None:
        return RigidSupportMarkerModel(hand_length_mm=hand_length_mm)
    if not mset.needs_static:
        return mset.marker_model(hand_length_mm)
    path = raw_dir / STATIC_FILE
    table = read_table(path, filters=[("subject", "=", subject)], producer="synth")
    trials = trials_from_table(table, tuple(manifest["static_markers"]), where=str(path))
    if not trials:
        raise DataError(f"{path}: no static trial for subject {subject}")
    static = {n: np.nanmean(trials[0].markers_mm[:, i], axis=0) for i, n in enumerate(trials[0].marker_names)}
    try:
        model = mset.marker_model(hand_length_mm, static)
        if not mset.model.functional_joints:
            return model
        centres = functional_centres(raw_dir, subject, manifest["tasks"], model, mset, static,
                                     chest or ChestFrameConfig())
        usable = {}
        for joint, c in centres.items():
            if c.n_frames < MIN_FUNCTIONAL_FRAMES or not c.shift_mm <= MAX_FUNCTIONAL_SHIFT_MM:
                log.warning("subject %d: the functional %s centre is not used (%d frames with both segments "
                            "tracked, %.1f mm from the landmark estimate; needs >= %d frames, <= %.0f mm): "
                            "the landmark estimate stays", subject, joint, c.n_frames, c.shift_mm,
                            MIN_FUNCTIONAL_FRAMES, MAX_FUNCTIONAL_SHIFT_MM)
                continue
            log.debug("subject %d: functional %s centre %.1f mm from the landmark estimate; "
                      "the segments' copies %.1f -> %.1f mm apart (median of %d frames)",
                      subject, joint, c.shift_mm, c.mismatch_prior_mm, c.mismatch_mm, c.n_frames)
            usable[joint] = c.point_mm
        return mset.marker_model(hand_length_mm, static, usable)
    except DataError as exc:
        raise DataError(f"{path}, subject {subject}: {exc}") from exc


def functional_centres(raw_dir: Path, subject: int, tasks: list[int], model: RigidSupportMarkerModel, mset: MarkerSet,
                       static_lab_mm: dict[str, np.ndarray], chest: ChestFrameConfig) -> dict[str, FunctionalCentre]:
    """The subject's shoulder, elbow and wrist centres from its recorded motion.

    See :mod:`pipeline.core.markers.functional_joints`.

    Every trial's upper-arm, forearm and hand clusters are fitted, in the trunk
    frame, to their positions in the static trial. The elbow is the point the
    upper-arm and forearm clusters carry together, the wrist the point the
    forearm and hand clusters carry together; the shoulder the point the upper-arm cluster
    carries with the trunk (with a moving shoulder, with the trunk translated
    by the acromion cluster's ``b_k``, :mod:`pipeline.core.markers.shoulder`).
    Each starts from, and is pulled weakly toward, its landmark estimate.

    Returns
    -------
    dict
        ``shoulder``, ``elbow`` and ``wrist``: :class:`~pipeline.core.markers.functional_joints.FunctionalCentre`,
        static trial's trunk frame.
    """
    cset = mset.cluster_set()
    at = static_in_trunk(static_lab_mm, cset)
    prior = landmark_centres(at, cset, mset.model.shoulder_inset_mm)
    # The trials as calibrate and identify see them: arm markers in the trunk frame, the shoulder's b_k.
    data = load_subject(raw_dir, subject, list(tasks), model, chest)
    bounds = np.cumsum([0, *(len(cset.clusters[s]) for s in SUPPORTS)])
    (R_u, o_u), (R_f, o_f), (R_h, o_h) = (
        fast_kabsch_frames(data.markers_mm[:, a:b], np.array([at[n] for n in model.marker_names[a:b]]))
        for a, b in zip(bounds[:-1], bounds[1:], strict=True))
    base = np.zeros_like(o_u) if data.base_motion is None else data.base_motion.offset_mm
    trunk_R = np.broadcast_to(np.eye(3), R_u.shape)
    return {
        "shoulder": shared_point(R_u, o_u, trunk_R, base, prior["shoulder"]),
        "elbow": shared_point(R_u, o_u, R_f, o_f, prior["elbow"]),
        "wrist": shared_point(R_f, o_f, R_h, o_h, prior["wrist"]),
    }


def check_marker_names(manifest: dict[str, Any], where: Path) -> None:
    """The dataset's marker set must have a marker model, and its markers must be there."""
    marker_model = manifest.get("marker_model", DEFAULT_MARKER_MODEL)
    arm = tuple(manifest.get("arm_markers", ()))
    chest = tuple(manifest.get("chest_markers", ()))
    mset = manifest_markerset(manifest, where)
    if mset is not None and marker_model == str(mset.model.kind):
        expected_arm, expected_ref = mset.model_markers, mset.trunk_markers
    elif mset is None and marker_model == DEFAULT_MARKER_MODEL:
        expected_arm, expected_ref = RigidSupportMarkerModel().marker_names, CHEST_MARKER_NAMES
    else:
        raise DataError(
            f"{where}: the dataset's marker model is {marker_model!r}, for which no marker model is plugged in; "
            f"known: {DEFAULT_MARKER_MODEL} (generated data), or a marker set in the manifest (marker_set, "
            "written by +stage=synth with dataset.source=recorded)"
        )
    missing_arm = [n for n in expected_arm if n not in arm]
    if missing_arm or (mset is None and arm != tuple(expected_arm)):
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

    With a moving shoulder (``model.shoulder_cluster``) the cluster's markers
    are expressed in the same frame and tracked (:func:`~pipeline.core.markers.shoulder.track_cluster`);
    a frame without a cluster pose has no base for the chain, so its arm
    markers are left out (NaN) and it counts as a frame without a trunk frame.

    Raises
    ------
    DataError
        If the subject has no trial among ``tasks``.
    """
    trials = read_subject_trials(raw_dir, subject, list(tasks))
    if not trials:
        raise DataError(f"{raw_dir}: subject {subject} has no trial among tasks {list(tasks)}")
    cluster = model.shoulder_cluster
    names = model.marker_names + (cluster.names if cluster is not None else ())
    n_arm = len(model.marker_names)
    arms, oks, bridged, outliers, motions, absent = [], [], [], [], [], []
    for trial in trials:
        reference = trial.select(model.reference_names)
        points, fit = arm_in_chest_frame(
            trial.select(names), reference, model.reference_layout_mm,
            outlier_mm=chest.outlier_mm, smooth_frames=chest.smooth_frames, max_gap_frames=chest.max_gap_frames,
        )
        arm, ok = points[:, :n_arm], fit.ok
        absent.append(absent_reference(reference, tuple(model.reference_names)))
        if absent[-1]:  # no trunk frame to trust: the trial's markers are left out (identify says why)
            arm, ok = np.full_like(arm, np.nan), np.zeros_like(ok)
            points = np.full_like(points, np.nan)
        if cluster is not None:
            motion = track_cluster(points[:, n_arm:], cluster, chest.max_gap_frames)
            arm = np.where(motion.ok[:, None, None], arm, np.nan)
            ok = ok & motion.ok
            motions.append(motion)
        arms.append(arm)
        oks.append(ok)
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
        base_motion=BaseMotion.concatenate(motions) if cluster is not None else None,
        reference_absent=tuple(absent),
    )
