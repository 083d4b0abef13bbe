"""Marker models for skin-marker clusters, built from a static calibration trial.

Recorded data without Phase Space supports (the UE-ADL Vicon set: clusters of
4 markers on the upper arm, forearm and hand, a sternum marker and two acromion
clusters, anatomical landmarks in a static trial) plug into the same
14-parameter model (:class:`~pipeline.core.markers.models.RigidSupportMarkerModel`):
each cluster plays the part of a rigid support whose layout is measured in
the static trial instead of known from a drawing.

From the static trial (mean marker positions, lab frame):

1. a trunk frame (the base frame, x right, y forward, z up as in
   ``ARM_MODEL.md``), by the trunk's kind:

   - ``sternum_acromions``: origin at the sternum marker, x from the left to
     the right acromion cluster's centroid, y = z_lab x x, z = x x y;
   - ``isb_thorax`` (:func:`isb_thorax_frame`): the thorax frame of the ISB
     recommendation (Wu et al. 2005, J. Biomech. 38:981) from IJ, PX, C7 and
     T8, its axes renamed to the project's (ISB Z, X, Y are x, y, z here);

   its markers' static positions in it are the layout a per-frame rigid fit
   uses;
2. joint centres: elbow = mid-epicondyles, wrist = mid-styloids, shoulder =
   the greater tubercle moved ``shoulder_inset_mm`` medially (the
   gleno-humeral centre lies medial to it) or, where no greater tubercle is
   marked, the acromion marker moved ``acromion_inset_mm`` down the trunk's
   z (the gleno-humeral centre lies below the acromion; Rab et al. 2002,
   Gait Posture 15:113, put it at about 17 % of the acromion-to-elbow
   distance, some 50 mm on an adult); where no medial epicondyle is marked
   (Plug-in Gait), the elbow axis is the normal of the plane of the shoulder
   centre, the elbow and the wrist centre (the static elbow must be flexed)
   and the elbow centre lies ``elbow_inset_mm`` medial of the lateral
   epicondyle marker along it (:func:`elbow_from_lateral`); so the first
   estimates ``l_ua = |elbow - shoulder|``, ``l_fa = |wrist - elbow|`` and the
   shoulder offset ``t``;
3. the static pose ``q_s``: q1-q3 from the upper-arm frame (y along the
   humerus, z from the medial to the lateral epicondyle, which is the elbow
   axis), q4 from the forearm direction, q5 from the styloid axis (radial side
   = +z at q5 = 0), q6 = q7 = 0;
4. each cluster's markers in its segment frame at ``q_s`` (forward
   kinematics, so the layout is consistent with the chain); ``along`` is the
   cluster's mean position along the segment, ``angle = radial = 0``, and the
   layout is the rest.

Calibration (eq. 1-2) then refines the 14 parameters within ``D_p`` around
these first estimates, exactly as for the Phase Space supports.

With ``moving_shoulder`` (``model.moving_shoulder`` of the marker-set file,
:mod:`pipeline.core.markers.markerset`; on in ``conf/markerset/ue_adl.yaml``) the model also carries the
arm-side acromion cluster's static layout (:class:`ClusterMarkerModel`), and
the shoulder centre follows that cluster (or one acromion marker) frame by frame
(:mod:`pipeline.core.markers.shoulder`): ``t`` is then the centre at the static
pose, and calibration estimates it as the joint centre's offset from the
cluster.

A cluster may have fewer than three markers (Plug-in Gait: RUPA and RELB on the
upper arm, RFIN alone on the hand): the chain, not the cluster, fixes each
segment's pose, so one or two markers of a segment placed by the static trial
suffice wherever the segment's joint angles show in them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.core.arm.chain import axis_rotation, forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.markers.models import SUPPORTS, RigidSupportMarkerModel
from pipeline.core.markers.shoulder import ShoulderCluster
from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.types import FloatArray


@dataclass(frozen=True)
class ClusterMarkerSet:
    """Names of a cluster marker set: clusters, trunk reference and landmarks, and its options.

    ``right_shoulder`` is the acromion cluster (or the one acromion marker) on the
    side of the modelled (right) arm. ``moving_shoulder``: the shoulder centre
    follows it frame by frame (a translation of the chain's base,
    :mod:`pipeline.core.markers.shoulder`); False keeps it fixed in the trunk
    frame (the paper's chain).

    ``thorax`` (IJ, PX, C7, T8) makes the trunk an ISB thorax
    (:func:`isb_thorax_frame`): those four are then the trunk reference,
    ``sternum`` is IJ and ``right_shoulder`` is tracked beside them, not fitted
    with them. A landmark may be a cluster or trunk marker too. ``acromion`` is
    the shoulder's landmark where ``greater_tubercle`` is None; without
    ``medial_epicondyle`` the elbow comes from the lateral epicondyle
    (:func:`elbow_from_lateral`). ``acromion_inset_mm`` and ``elbow_inset_mm``
    are those estimates' insets (module docstring, 2).
    """

    name: str
    clusters: dict[str, tuple[str, ...]]  # support name -> its markers
    sternum: str
    left_shoulder: tuple[str, ...]
    right_shoulder: tuple[str, ...]
    greater_tubercle: str | None
    lateral_epicondyle: str
    medial_epicondyle: str | None
    radial_styloid: str
    ulnar_styloid: str
    moving_shoulder: bool = False
    thorax: tuple[str, ...] = ()
    acromion: str | None = None
    acromion_inset_mm: float = 50.0
    elbow_inset_mm: float = 35.0

    @property
    def arm_markers(self) -> tuple[str, ...]:
        """The clusters' markers, support by support (upper arm, forearm, hand)."""
        return tuple(n for s in SUPPORTS for n in self.clusters[s])

    @property
    def trunk_markers(self) -> tuple[str, ...]:
        """The trunk reference: the ISB thorax's four, or the sternum then the left and the right acromion cluster."""
        if self.thorax:
            return tuple(self.thorax)
        return (self.sternum, *self.left_shoulder, *self.right_shoulder)

    @property
    def landmarks(self) -> tuple[str, ...]:
        """The static trial's landmarks: shoulder (greater tubercle or acromion), epicondyles, styloids."""
        shoulder = self.greater_tubercle if self.greater_tubercle is not None else self.acromion
        names = (shoulder, self.lateral_epicondyle, self.medial_epicondyle, self.radial_styloid, self.ulnar_styloid)
        return tuple(n for n in names if n is not None)


#: The UE-ADL database's right-arm marker set (shared/data/ue_adl/README.md).
UE_ADL_RIGHT = ClusterMarkerSet(
    name="ue_adl_clusters",
    clusters={
        "upper_arm": tuple(f"RUAR{i}" for i in range(1, 5)),
        "forearm": tuple(f"RLAR{i}" for i in range(1, 5)),
        "hand": tuple(f"RHAN{i}" for i in range(1, 5)),
    },
    sternum="STRN",
    left_shoulder=tuple(f"LSHO{i}" for i in range(1, 5)),
    right_shoulder=tuple(f"RSHO{i}" for i in range(1, 5)),
    greater_tubercle="RGTH",
    lateral_epicondyle="RLEP",
    medial_epicondyle="RMEP",
    radial_styloid="RSPR",
    ulnar_styloid="RSPU",
    moving_shoulder=True,
)


class ClusterMarkerModel(RigidSupportMarkerModel):
    """The 14-parameter model with layouts from a static trial and, optionally, a moving shoulder.

    Parameters
    ----------
    shoulder_cluster : ShoulderCluster or None
        The cluster the shoulder centre follows (None: fixed in the trunk frame).
    **kwargs
        As :class:`~pipeline.core.markers.models.RigidSupportMarkerModel`.
    """

    def __init__(self, *, shoulder_cluster: ShoulderCluster | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.shoulder_cluster = shoulder_cluster


def _unit(v: FloatArray, what: str) -> FloatArray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-6:
        raise DataError(f"static trial: cannot build the {what} direction (degenerate landmarks)")
    return v / n


def isb_thorax_frame(ij: FloatArray, px: FloatArray, c7: FloatArray, t8: FloatArray
                     ) -> tuple[FloatArray, FloatArray]:
    """The ISB thorax frame (Wu et al. 2005) in the project's axes: rotation ``R`` (3, 3) and origin ``o`` (3,).

    ISB defines, from the incisura jugularis IJ, the processus xiphoideus PX
    and the spinous processes of C7 and T8: origin IJ; ``Y_t`` from the
    midpoint of PX and T8 to the midpoint of IJ and C7 (up); ``Z_t``
    perpendicular to the plane of IJ, C7 and the PX/T8 midpoint, pointing to
    the right; ``X_t = Y_t x Z_t`` (forward). The project's base frame
    (``ARM_MODEL.md``: x right, y forward, z up) takes them as x = ``Z_t``
    (right), y = ``X_t`` (forward), z = ``Y_t`` (up), so
    ``R = [Z_t, X_t, Y_t]`` (columns), right-handed like ISB's own, and
    angles relative to it mean what they mean relative to ISB's thorax.
    ``Y_t`` lies in the plane that ``Z_t`` is normal to, so the three are
    orthonormal without a correction.

    Parameters
    ----------
    ij, px, c7, t8 : array, shape (3,)
        The four markers, lab frame, mm.

    Raises
    ------
    DataError
        If the markers do not span a frame (coincident, or IJ, C7 and the
        PX/T8 midpoint in a line).
    """
    ij, px, c7, t8 = (np.asarray(v, dtype=float) for v in (ij, px, c7, t8))
    lower = 0.5 * (px + t8)
    y_up = _unit(0.5 * (ij + c7) - lower, "thorax long (PX/T8 to IJ/C7)")
    z_right = _unit(np.cross(c7 - ij, lower - ij), "thorax right (normal of IJ, C7, PX/T8)")
    x_forward = np.cross(y_up, z_right)
    return np.column_stack([z_right, x_forward, y_up]), ij


def trunk_frame(static_mm: dict[str, FloatArray], markers: ClusterMarkerSet) -> tuple[FloatArray, FloatArray]:
    """Trunk-to-lab rotation ``R`` (3, 3) and origin ``o`` (3,) from the static trunk markers."""
    if markers.thorax:
        return isb_thorax_frame(*(static_mm[n] for n in markers.thorax))
    left = np.mean([static_mm[n] for n in markers.left_shoulder], axis=0)
    right = np.mean([static_mm[n] for n in markers.right_shoulder], axis=0)
    x = _unit(right - left, "left-to-right shoulder")
    y = _unit(np.cross([0.0, 0.0, 1.0], x), "anterior")
    z = np.cross(x, y)
    return np.column_stack([x, y, z]), np.asarray(static_mm[markers.sternum], dtype=float)


def _perpendicular(v: FloatArray, axis: FloatArray, what: str) -> FloatArray:
    return _unit(v - np.dot(v, axis) * axis, what)


def static_pose(
    shoulder: FloatArray, elbow: FloatArray, wrist: FloatArray, elbow_axis: FloatArray, styloid_axis: FloatArray
) -> FloatArray:
    """The chain's pose ``q_s`` (7,) closest to the static landmarks (see the module docstring)."""
    y_ua = _unit(elbow - shoulder, "humerus")
    z_ua = _perpendicular(elbow_axis, y_ua, "elbow axis")
    R_ua = np.column_stack([np.cross(y_ua, z_ua), y_ua, z_ua])
    # R_ua = Ry(q1) Rz(q2) Rx(q3): intrinsic y-z-x Euler angles.
    q1, q2, q3 = Rotation.from_matrix(R_ua).as_euler("YZX")
    forearm_local = R_ua.T @ _unit(wrist - elbow, "forearm")
    q4 = float(np.arctan2(-forearm_local[0], forearm_local[1]))
    # Styloid axis in the frame after the elbow: Ry(q5) e_z = (sin q5, 0, cos q5).
    s = axis_rotation(2, q4).T @ R_ua.T @ styloid_axis
    q5 = float(np.arctan2(s[0], s[2]))
    return np.array([q1, q2, q3, q4, q5, 0.0, 0.0])


def static_in_trunk(static_lab_mm: dict[str, FloatArray], markers: ClusterMarkerSet) -> dict[str, FloatArray]:
    """Every static-trial marker in the trunk frame of the static trial (:func:`trunk_frame`), mm."""
    R_t, o_t = trunk_frame(static_lab_mm, markers)
    return {n: R_t.T @ (np.asarray(p, dtype=float) - o_t) for n, p in static_lab_mm.items()}


#: Without a medial epicondyle the static elbow must be flexed at least this much (deg) to give its axis.
MIN_STATIC_FLEXION_DEG = 20.0


def elbow_from_lateral(shoulder: FloatArray, lateral: FloatArray, wrist: FloatArray, inset_mm: float
                       ) -> tuple[FloatArray, FloatArray]:
    """The elbow centre and axis from the lateral epicondyle alone (no medial epicondyle marked).

    A hinge's forearm turns in the plane normal to its axis, and the upper arm
    lies in that plane too, so at a flexed static elbow the axis is the
    normal of the plane through the shoulder centre ``s``, the elbow centre
    ``e`` and the wrist centre ``w``, ``n = (e - s) x (w - e)`` normalised
    (pointing lateral for a flexed right elbow: the upper-arm frame's +z). The
    elbow centre lies on the axis, ``inset_mm`` medial of the lateral
    epicondyle marker: ``e = lateral - inset_mm n``. The two define each
    other; the fixed point is found by iterating from ``e = lateral`` (the
    plane turns little as ``e`` moves by the inset).

    Returns
    -------
    elbow : array, shape (3,)
    axis : array, shape (3,)
        Unit vector, medial to lateral.

    Raises
    ------
    DataError
        If the elbow is flexed less than :data:`MIN_STATIC_FLEXION_DEG` (the plane is undetermined).
    """
    elbow = np.asarray(lateral, dtype=float)
    axis = np.zeros(3)
    for _ in range(50):
        upper, fore = elbow - shoulder, wrist - elbow
        normal = np.cross(upper, fore)
        sine = float(np.linalg.norm(normal)) / max(float(np.linalg.norm(upper) * np.linalg.norm(fore)), 1e-9)
        if not sine >= np.sin(np.deg2rad(MIN_STATIC_FLEXION_DEG)):
            bend = np.rad2deg(np.arcsin(min(sine, 1.0)))
            raise DataError(f"static trial: the arm bends {bend:.0f} deg at the elbow (shoulder, elbow estimate, "
                            "wrist); without a medial epicondyle the elbow axis comes from the flexed static elbow's "
                            f"plane and needs at least {MIN_STATIC_FLEXION_DEG:.0f} deg (or mark the medial "
                            "epicondyle)")
        axis = normal / np.linalg.norm(normal)
        moved = np.asarray(lateral, dtype=float) - inset_mm * axis
        if np.linalg.norm(moved - elbow) < 1e-9:
            break
        elbow = moved
    return elbow, axis


def _shoulder_and_wrist(at: dict[str, FloatArray], markers: ClusterMarkerSet,
                        shoulder_inset_mm: float) -> tuple[FloatArray, FloatArray]:
    if markers.greater_tubercle is not None:
        shoulder = at[markers.greater_tubercle] - np.array([shoulder_inset_mm, 0.0, 0.0])
    else:
        assert markers.acromion is not None  # the marker-set parser requires one of the two
        shoulder = at[markers.acromion] - np.array([0.0, 0.0, markers.acromion_inset_mm])
    return shoulder, 0.5 * (at[markers.radial_styloid] + at[markers.ulnar_styloid])


def _elbow(at: dict[str, FloatArray], markers: ClusterMarkerSet, shoulder: FloatArray,
           wrist: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Elbow centre and (medial-to-lateral) axis from the epicondyles, or the lateral one alone."""
    lateral = at[markers.lateral_epicondyle]
    if markers.medial_epicondyle is None:
        return elbow_from_lateral(shoulder, lateral, wrist, markers.elbow_inset_mm)
    medial = at[markers.medial_epicondyle]
    return 0.5 * (lateral + medial), lateral - medial


def landmark_centres(static_trunk_mm: dict[str, FloatArray], markers: ClusterMarkerSet,
                     shoulder_inset_mm: float) -> dict[str, FloatArray]:
    """Shoulder, elbow and wrist centres (trunk frame, mm) from the static trial's landmarks (module docstring, 2)."""
    shoulder, wrist = _shoulder_and_wrist(static_trunk_mm, markers, shoulder_inset_mm)
    return {"shoulder": shoulder, "elbow": _elbow(static_trunk_mm, markers, shoulder, wrist)[0], "wrist": wrist}


def cluster_model_from_static(
    static_lab_mm: dict[str, FloatArray],
    markers: ClusterMarkerSet = UE_ADL_RIGHT,
    *,
    hand_length_mm: float = 80.0,
    shoulder_inset_mm: float = 25.0,
    centres_mm: dict[str, FloatArray] | None = None,
) -> ClusterMarkerModel:
    """A subject's cluster marker model and first parameter estimate from a static trial.

    Parameters
    ----------
    static_lab_mm : dict of str to array, shape (3,)
        Mean position of every marker and landmark over the static trial, lab frame.
    markers : ClusterMarkerSet
    hand_length_mm : float
        Wrist to hand centre (not calibrated).
    shoulder_inset_mm : float
        Medial distance from the greater tubercle to the shoulder centre.
    centres_mm : dict of str to array, shape (3,), optional
        ``shoulder``, ``elbow`` and/or ``wrist`` centre in the static trial's trunk frame, in
        place of the landmark estimates (functional centres,
        :func:`pipeline.core.subjects.loading.functional_centres`); the static
        pose, bone lengths and layouts then follow from them.

    Returns
    -------
    ClusterMarkerModel
        With a :class:`~pipeline.core.markers.shoulder.ShoulderCluster` (the
        ``right_shoulder`` markers, or the one acromion marker, at their static
        positions in the trunk frame) when ``markers.moving_shoulder``.
    """
    # One label may serve several roles: each is named once.
    needed = tuple(dict.fromkeys(markers.arm_markers + markers.trunk_markers + markers.right_shoulder
                                 + markers.landmarks))
    missing = [n for n in needed if n not in static_lab_mm or not np.all(np.isfinite(static_lab_mm[n]))]
    if missing:
        raise DataError(f"static trial lacks marker(s) {missing}")
    at = static_in_trunk(static_lab_mm, markers)

    centres = landmark_centres(at, markers, shoulder_inset_mm)
    centres |= {k: np.asarray(v, dtype=float) for k, v in (centres_mm or {}).items() if k in centres}
    shoulder, elbow, wrist = centres["shoulder"], centres["elbow"], centres["wrist"]
    if markers.medial_epicondyle is None:
        # The normal of the plane through the centres in use (module docstring, 2).
        elbow_axis = _unit(np.cross(elbow - shoulder, wrist - elbow), "elbow axis")
    else:
        elbow_axis = at[markers.lateral_epicondyle] - at[markers.medial_epicondyle]
    q_s = static_pose(shoulder, elbow, wrist, elbow_axis, at[markers.radial_styloid] - at[markers.ulnar_styloid])
    l_ua, l_fa = float(np.linalg.norm(elbow - shoulder)), float(np.linalg.norm(wrist - elbow))
    pose = forward_kinematics(q_s, ArmGeometry(l_ua, l_fa, hand_length_mm, tuple(shoulder)))
    params = [l_ua, l_fa, *shoulder.tolist()]
    layouts = {}
    for i, support in enumerate(SUPPORTS):
        R, origin = pose.frames[0, i], pose.points_mm[0, i]
        local = np.array([R.T @ (at[n] - origin) for n in markers.clusters[support]])
        along = float(local[:, 1].mean())
        layouts[support] = local - np.array([0.0, along, 0.0])
        params += [along, 0.0, 0.0]
    shoulder_cluster = None
    if markers.moving_shoulder:
        names = tuple(markers.right_shoulder)
        if len(names) in (0, 2):
            raise DataError(f"marker set {markers.name}: a moving shoulder needs one acromion marker or a cluster "
                            f"of at least 3, got {list(names)}")
        shoulder_cluster = ShoulderCluster(names=names, layout_mm=np.array([at[n] for n in names]))
    return ClusterMarkerModel(
        shoulder_cluster=shoulder_cluster,
        hand_length_mm=hand_length_mm,
        layouts_mm=layouts,
        nominal_params=np.array(params),
        marker_names=markers.arm_markers,
        reference_names=markers.trunk_markers,
        reference_layout_mm=np.array([at[n] for n in markers.trunk_markers]),
        marker_set=markers.name,
    )
