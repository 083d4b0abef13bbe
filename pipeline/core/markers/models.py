"""Marker models: predicted marker positions ``f(q, p_G)`` and their Jacobians.

A marker model maps joint angles and a parameter vector to marker positions in
the chest-plate frame. :class:`MarkerModel` is the interface every stage uses;
:class:`RigidSupportMarkerModel` is the paper's 14-parameter model of Phase
Space rigid supports (6 + 6 + 4 markers). A recorded dataset with another
marker set (skin-marker clusters, no chest plate) provides its own subclass.

The 14 parameters ``p_G`` (:data:`PARAM_NAMES`, units in the names) are

* ``l_ua_mm, l_fa_mm``: bone lengths;
* ``t_x_mm, t_y_mm, t_z_mm``: shoulder offset from the chest-plate origin;
* per support (``upper_arm``, ``forearm``, ``hand``): ``along`` (distance of the
  support centre along the segment axis, local y, from the segment's proximal
  joint), ``angle`` (rotation of the support about the segment axis) and
  ``radial`` (distance of the support centre from the axis).

A marker with support-local coordinates ``c`` sits in its segment frame at
``Ry(angle) (c + (0, 0, radial)) + (0, along, 0)``: ``angle = 0`` puts the
support on the segment's local +z side (up, at the zero pose).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from pipeline.core.arm.chain import ArmPose, axis_rotation, forward_kinematics, point_jacobian
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.markers.shoulder import ShoulderCluster
from pipeline.core.vocabulary.types import FloatArray

SUPPORTS = ("upper_arm", "forearm", "hand")
SUPPORT_PARAM_KINDS = ("along_mm", "angle_rad", "radial_mm")
PARAM_NAMES: tuple[str, ...] = (
    "l_ua_mm",
    "l_fa_mm",
    "t_x_mm",
    "t_y_mm",
    "t_z_mm",
    *(f"{s}_{k}" for s in SUPPORTS for k in SUPPORT_PARAM_KINDS),
)
N_PARAMS = len(PARAM_NAMES)


def params_geometry(params: FloatArray, hand_length_mm: float) -> ArmGeometry:
    """The arm of calibrated parameters ``p_G`` (PARAM_NAMES order): bone lengths and shoulder offset (mm)."""
    p = np.asarray(params, dtype=float)
    return ArmGeometry(
        l_ua_mm=float(p[0]), l_fa_mm=float(p[1]), l_hand_mm=float(hand_length_mm),
        shoulder_mm=(float(p[2]), float(p[3]), float(p[4])),
    )


# Known rigid layouts of the Phase Space supports, support-local mm
# (x across the segment, y along it, z away from the skin). Not coplanar, so
# each support alone fixes its segment's pose.
UPPER_ARM_LAYOUT_MM = np.array(
    [[-22.0, -40.0, 0.0], [22.0, -40.0, 0.0], [-22.0, 0.0, 12.0],
     [22.0, 0.0, 12.0], [-22.0, 40.0, 0.0], [22.0, 40.0, 0.0]]
)
FOREARM_LAYOUT_MM = np.array(
    [[-20.0, -35.0, 0.0], [20.0, -35.0, 0.0], [-20.0, 0.0, 10.0],
     [20.0, 0.0, 10.0], [-20.0, 35.0, 0.0], [20.0, 35.0, 0.0]]
)
HAND_LAYOUT_MM = np.array([[-25.0, -15.0, 0.0], [25.0, -15.0, 0.0], [-20.0, 18.0, 10.0], [20.0, 18.0, 0.0]])
#: Chest plate in its own frame (the base frame of the arm): origin at its centre.
CHEST_LAYOUT_MM = np.array([[-50.0, 0.0, 40.0], [50.0, 0.0, 40.0], [-50.0, 0.0, -40.0], [50.0, 12.0, -40.0]])
CHEST_MARKER_NAMES = tuple(f"chest_{i + 1}" for i in range(len(CHEST_LAYOUT_MM)))

#: Nominal ("first manual estimate") parameter values, in PARAM_NAMES order.
NOMINAL_PARAMS = np.array(
    [300.0, 260.0,            # bone lengths
     180.0, -60.0, 110.0,     # shoulder offset from the chest plate
     150.0, np.pi / 2, 50.0,  # upper-arm support on the lateral side
     170.0, 0.0, 40.0,        # forearm support on the dorsal side near the wrist
     55.0, 0.0, 25.0]         # hand support on the back of the hand
)


class MarkerModel(ABC):
    """Interface of a marker model ``f(q, p)`` used by calibration and identification.

    Attributes
    ----------
    marker_names : tuple of str
        Arm markers in the order of the model's outputs.
    param_names : tuple of str
        Names (with units) of the parameter vector's entries.
    nominal_params : array, shape (n_params,)
        First estimate of the parameters.
    shoulder_cluster : ShoulderCluster or None
        The markers the shoulder centre follows frame by frame
        (:mod:`pipeline.core.markers.shoulder`); None: the shoulder is fixed in
        the trunk frame (the paper's model).
    support_slices : dict of str to slice
        The markers of each support (:data:`SUPPORTS`) in the model's output.
    """

    marker_names: tuple[str, ...]
    param_names: tuple[str, ...]
    nominal_params: FloatArray
    support_slices: dict[str, slice]
    shoulder_cluster: ShoulderCluster | None = None

    @property
    def n_markers(self) -> int:
        """Arm markers the model predicts."""
        return len(self.marker_names)

    @property
    def n_params(self) -> int:
        """Entries of the parameter vector."""
        return len(self.param_names)

    @abstractmethod
    def geometry(self, params: FloatArray) -> ArmGeometry:
        """Arm geometry (bone lengths, shoulder position) implied by ``params``."""

    @abstractmethod
    def predict(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        """Marker positions, shape (n, n_markers, 3) in mm, for q of shape (n, 7)."""

    @abstractmethod
    def predict_with_pose(self, q_rad: FloatArray, params: FloatArray) -> tuple[FloatArray, ArmPose]:
        """Marker positions and the arm's forward kinematics they come from (for drawing the skeleton).

        Parameters
        ----------
        q_rad : array, shape (n, 7)
            Joint angles, rad.
        params : array, shape (n_params,)
            The model's parameters (:attr:`param_names`, units in the names).

        Returns
        -------
        markers_mm : array, shape (n, n_markers, 3)
            What :meth:`predict` returns, mm in the chest-plate frame.
        pose : ArmPose
            The forward kinematics of ``q_rad`` on :meth:`geometry` of ``params`` (points in mm).
        """

    @abstractmethod
    def jacobian_q(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        """d markers / d q, shape (n, n_markers, 3, 7) in mm/rad."""

    @abstractmethod
    def jacobian_params(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        """d markers / d params, shape (n, n_markers, 3, n_params)."""


@dataclass(frozen=True)
class _SupportState:
    """Positions of one support's markers and the pieces their derivatives need."""

    positions_mm: FloatArray  # (n, m, 3)
    local_rotated_mm: FloatArray  # (m, 3): Ry(angle) (c + radial e_z), segment frame


class RigidSupportMarkerModel(MarkerModel):
    """The paper's 14-parameter model: three rigid marker supports on the arm.

    Parameters
    ----------
    hand_length_mm : float
        Wrist-to-hand-centre distance; not one of the 14 calibrated parameters.
    layouts_mm : dict of str to array, shape (m, 3)
        Rigid marker layout of each support, support-local mm.
    nominal_params : array, shape (14,)
        First estimate of the parameters.
    marker_names : tuple of str, optional
        Names of the markers in layout order (default ``upper_arm_1`` ...).
    reference_names, reference_layout_mm : tuple of str, array (k, 3)
        The trunk markers that define the base frame and their layout in it
        (default: the Phase Space chest plate).
    marker_set : str
        The marker set's name, as in the raw dataset's manifest.
    """

    param_names = PARAM_NAMES

    def __init__(
        self,
        hand_length_mm: float = 80.0,
        layouts_mm: dict[str, FloatArray] | None = None,
        nominal_params: FloatArray | None = None,
        marker_names: tuple[str, ...] | None = None,
        reference_names: tuple[str, ...] = CHEST_MARKER_NAMES,
        reference_layout_mm: FloatArray = CHEST_LAYOUT_MM,
        marker_set: str = "rigid_support",
    ) -> None:
        self.hand_length_mm = float(hand_length_mm)
        self.layouts_mm = {
            "upper_arm": UPPER_ARM_LAYOUT_MM,
            "forearm": FOREARM_LAYOUT_MM,
            "hand": HAND_LAYOUT_MM,
            **(layouts_mm or {}),
        }
        self.nominal_params = np.array(NOMINAL_PARAMS if nominal_params is None else nominal_params, dtype=float)
        generated = tuple(f"{s}_{i + 1}" for s in SUPPORTS for i in range(len(self.layouts_mm[s])))
        if marker_names is not None and len(marker_names) != len(generated):
            raise ValueError(f"{len(marker_names)} marker names for {len(generated)} layout markers")
        self.marker_names = tuple(marker_names) if marker_names is not None else generated
        #: The trunk reference: markers whose rigid fit to this layout gives the base frame.
        self.reference_names = tuple(reference_names)
        self.reference_layout_mm = np.asarray(reference_layout_mm, dtype=float)
        #: Name of the marker set (the raw manifest's ``marker_model``).
        self.marker_set = marker_set
        counts = [len(self.layouts_mm[s]) for s in SUPPORTS]
        bounds = np.cumsum([0, *counts])
        #: slice of each support's markers in the model's output.
        self.support_slices = {s: slice(bounds[i], bounds[i + 1]) for i, s in enumerate(SUPPORTS)}

    def geometry(self, params: FloatArray) -> ArmGeometry:
        return params_geometry(params, self.hand_length_mm)

    def _support(self, pose: ArmPose, params: FloatArray, index: int) -> _SupportState:
        along, angle, radial = params[5 + 3 * index: 8 + 3 * index]
        layout = self.layouts_mm[SUPPORTS[index]]
        local = (axis_rotation(1, angle) @ (layout + np.array([0.0, 0.0, radial])).T).T
        local = local + np.array([0.0, along, 0.0])
        R = pose.frames[:, index]  # (n, 3, 3)
        origin = pose.points_mm[:, index]  # shoulder, elbow, wrist
        positions = origin[:, None, :] + np.einsum("nij,mj->nmi", R, local)
        return _SupportState(positions_mm=positions, local_rotated_mm=local - np.array([0.0, along, 0.0]))

    def predict(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        params = np.asarray(params, dtype=float)
        pose = forward_kinematics(q_rad, self.geometry(params))
        return np.concatenate([self._support(pose, params, i).positions_mm for i in range(3)], axis=1)

    def predict_with_pose(self, q_rad: FloatArray, params: FloatArray) -> tuple[FloatArray, ArmPose]:
        """Marker positions, shape (n, n_markers, 3) mm, and the arm's forward kinematics."""
        params = np.asarray(params, dtype=float)
        pose = forward_kinematics(q_rad, self.geometry(params))
        markers = np.concatenate([self._support(pose, params, i).positions_mm for i in range(3)], axis=1)
        return markers, pose

    def jacobian_q(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        params = np.asarray(params, dtype=float)
        pose = forward_kinematics(q_rad, self.geometry(params))
        last_joint = (2, 4, 6)
        blocks = [
            point_jacobian(pose, self._support(pose, params, i).positions_mm, last_joint[i]) for i in range(3)
        ]
        return np.concatenate(blocks, axis=1)

    def jacobian_params(self, q_rad: FloatArray, params: FloatArray) -> FloatArray:
        params = np.asarray(params, dtype=float)
        pose = forward_kinematics(q_rad, self.geometry(params))
        n = pose.points_mm.shape[0]
        J = np.zeros((n, self.n_markers, 3, N_PARAMS))
        R_ua, R_fa = pose.frames[:, 0], pose.frames[:, 1]
        for i, support in enumerate(SUPPORTS):
            sl = self.support_slices[support]
            state = self._support(pose, params, i)
            R = pose.frames[:, i]
            angle = params[6 + 3 * i]
            # Shoulder offset moves every arm marker rigidly.
            J[:, sl, :, 2:5] = np.eye(3)
            # Bone lengths move the elbow (forearm and hand supports) and the wrist (hand).
            if i >= 1:
                J[:, sl, :, 0] = R_ua[:, None, :, 1]
            if i >= 2:
                J[:, sl, :, 1] = R_fa[:, None, :, 1]
            J[:, sl, :, 5 + 3 * i] = R[:, None, :, 1]  # along: segment axis
            # d/d angle of Ry(angle) v = e_y x (Ry(angle) v).
            d_local = np.cross(np.array([0.0, 1.0, 0.0]), state.local_rotated_mm)
            J[:, sl, :, 6 + 3 * i] = np.einsum("nij,mj->nmi", R, d_local)
            radial_dir = axis_rotation(1, angle)[:, 2]
            J[:, sl, :, 7 + 3 * i] = (R @ radial_dir)[:, None, :]
        return J
