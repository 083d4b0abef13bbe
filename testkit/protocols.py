"""Recordings in a lab's marker protocol from the synthetic arm (test helper).

Virtual markers sit at anatomical places on the synthetic trunk, shoulder
girdle and arm segments (:class:`Placement`); :func:`place_markers` puts them
in the lab for given segment poses, and :func:`write_protocol_folder` writes a
small folder of C3D trials and static trials as a lab in that protocol would
hand it over, with the true joint angles beside it. The protocols are those
of the shipped marker-set files ``conf/markerset/isb_upper_limb.yaml`` and
``conf/markerset/plugin_gait_upper.yaml``. The files are in the project's
frame with the protocol's labels; :func:`testkit.recordings.rewrite_folder`
writes them again as TRC, in another lab's axes or relabelled.

The synthetic body:

- the thorax frame is the arm's base frame (x right, y forward, z up); its
  markers are placed so that their ISB construction gives exactly that frame,
  and it moves in the lab (a slow sway and drift);
- the shoulder girdle translates the shoulder centre by ``b_k`` relative to
  the thorax (elevation with the arm, some protraction), zero in the static
  trial; the acromion marker rides on it;
- the arm is the project's chain (``ARM_MODEL.md``) on that moving base;
  landmark markers sit a few mm off the ideal places (an epicondyle is not
  exactly on the axis, a wrist bar sits on the back of the wrist), so the
  marker-set file's first estimates are not exact and calibration has work
  to do.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core.arm.chain import ArmPose, axis_rotation, forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.stages.synth.formats import write_c3d
from testkit.arm_synthetic import trajectory

#: Where a placement's offset is measured from: a point of the chain (ArmPose.points_mm index) or the thorax origin.
ANCHORS = {"shoulder": 0, "elbow": 1, "wrist": 2, "hand": 3}
#: The frame a placement's offset is in: the thorax (base) frame, or a segment's (ArmPose.frames index).
BODIES = {"thorax": None, "girdle": None, "upper_arm": 0, "forearm": 1, "hand": 2}


@dataclass(frozen=True)
class Placement:
    """Where one virtual marker sits.

    Attributes
    ----------
    body : str
        ``thorax`` (fixed in the base frame), ``girdle`` (base frame, moves with the
        shoulder girdle's ``b_k``), ``upper_arm``, ``forearm`` or ``hand`` (segment frames:
        y along the segment, z lateral / radial at the zero pose, x = y x z).
    offset_mm : tuple of float
        The marker in that body's frame, mm, from ``anchor``.
    anchor : str
        ``origin`` (thorax origin; ``thorax`` only), or ``shoulder``, ``elbow``, ``wrist``, ``hand``.
    """

    body: str
    offset_mm: tuple[float, float, float]
    anchor: str = "origin"


def _thorax(ij: str, px: str, c7: str, t8: str, lower_mm: float) -> dict[str, Placement]:
    """Four thorax markers whose ISB frame is the base frame itself (the PX/T8 midpoint right below the IJ/C7 one)."""
    return {
        ij: Placement("thorax", (0.0, 0.0, 0.0)),
        c7: Placement("thorax", (0.0, -140.0, 60.0)),
        px: Placement("thorax", (0.0, 30.0, -lower_mm)),
        t8: Placement("thorax", (0.0, -170.0, -lower_mm)),
    }


#: The ISB upper-limb protocol (conf/markerset/isb_upper_limb.yaml), right arm.
ISB_UPPER_LIMB: dict[str, Placement] = {
    **_thorax("IJ", "PX", "C7", "T8", 180.0),
    "RAC": Placement("girdle", (4.0, -6.0, 46.0), "shoulder"),
    "RUA1": Placement("upper_arm", (-20.0, 120.0, 45.0), "shoulder"),
    "RUA2": Placement("upper_arm", (22.0, 125.0, 47.0), "shoulder"),
    "RUA3": Placement("upper_arm", (-16.0, 180.0, 44.0), "shoulder"),
    "RUA4": Placement("upper_arm", (18.0, 185.0, 50.0), "shoulder"),
    "RLE": Placement("upper_arm", (-3.0, 2.0, 33.0), "elbow"),
    "RME": Placement("upper_arm", (2.0, -1.0, -38.0), "elbow"),
    "RRS": Placement("forearm", (-2.0, -3.0, 27.0), "wrist"),
    "RUS": Placement("forearm", (3.0, 2.0, -26.0), "wrist"),
    "RMC2": Placement("hand", (12.0, 75.0, 22.0), "wrist"),
    "RMC5": Placement("hand", (10.0, 68.0, -25.0), "wrist"),
}

#: The Plug-in Gait upper-body protocol (conf/markerset/plugin_gait_upper.yaml), right arm.
PLUGIN_GAIT_UPPER: dict[str, Placement] = {
    **_thorax("CLAV", "STRN", "C7", "T10", 220.0),
    "RSHO": Placement("girdle", (-5.0, 2.0, 48.0), "shoulder"),
    "RUPA": Placement("upper_arm", (-10.0, 160.0, 55.0), "shoulder"),
    "RELB": Placement("upper_arm", (-3.0, 2.0, 34.0), "elbow"),
    "RFRA": Placement("forearm", (55.0, 120.0, 5.0), "elbow"),
    "RWRA": Placement("forearm", (12.0, 0.0, 30.0), "wrist"),
    "RWRB": Placement("forearm", (12.0, 0.0, -30.0), "wrist"),
    "RFIN": Placement("hand", (15.0, 70.0, 5.0), "wrist"),
}

#: A synthetic subject: bone lengths, hand length and the shoulder centre in the thorax frame (mm).
SUBJECT_GEOMETRY = ArmGeometry(l_ua_mm=295.0, l_fa_mm=255.0, l_hand_mm=80.0, shoulder_mm=(175.0, -55.0, -40.0))
#: The static posture: arm 50 deg below the horizontal and turned out a little, elbow flexed 60 deg, hand in line.
STATIC_Q_RAD = np.array([-0.2, 0.3, -0.9, 1.05, 0.3, 0.0, 0.0])


@dataclass(frozen=True)
class SegmentPoses:
    """The synthetic body in one recording, frame by frame.

    Attributes
    ----------
    thorax_R : array, shape (n, 3, 3)
        Thorax (base) frame to lab rotation.
    thorax_o_mm : array, shape (n, 3)
        Thorax origin in the lab, mm.
    girdle_mm : array, shape (n, 3)
        The shoulder centre's displacement ``b_k`` in the thorax frame, mm.
    arm : ArmPose
        The chain's forward kinematics in the thorax frame, before the girdle's displacement.
    """

    thorax_R: np.ndarray
    thorax_o_mm: np.ndarray
    girdle_mm: np.ndarray
    arm: ArmPose


def segment_poses(q_rad: np.ndarray, geometry: ArmGeometry, rng: np.random.Generator | None,
                  girdle_mm: float = 15.0) -> SegmentPoses:
    """Segment poses of a trial (``rng``: a swaying thorax and a moving girdle) or a static trial (``rng=None``).

    The girdle elevates with the arm (``girdle_mm`` over the arm's elevation range) and
    protracts and retracts a little; the thorax turns by up to ~0.15 rad and drifts by 20 mm.
    """
    n = len(q_rad)
    arm = forward_kinematics(q_rad, geometry)
    if rng is None:
        return SegmentPoses(np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.tile([800.0, 400.0, 1300.0], (n, 1)),
                            np.zeros((n, 3)), arm)
    t = np.arange(n) / 100.0
    yaw = 0.15 * np.sin(0.6 * t + rng.uniform(0, 6))
    pitch = 0.06 * np.sin(0.4 * t + rng.uniform(0, 6))
    R = axis_rotation(2, yaw) @ axis_rotation(0, pitch)
    o = np.array([800.0, 400.0, 1300.0]) + 20.0 * np.sin(0.5 * t)[:, None] * np.array([1.0, 0.5, 0.2])
    elevation = (q_rad[:, 2] - STATIC_Q_RAD[2]) / 2.0  # ~ -1..1 over the trials' elevation range
    b = np.stack([2.0 * np.sin(0.8 * t), 6.0 * np.sin(0.7 * t + 1.0), girdle_mm * elevation], axis=1)
    return SegmentPoses(R, o, b, arm)


def place_markers(placements: dict[str, Placement], poses: SegmentPoses) -> dict[str, np.ndarray]:
    """Every placement's lab position, shape (n, 3) each, mm."""
    out = {}
    for name, p in placements.items():
        offset = np.asarray(p.offset_mm, dtype=float)
        if p.body == "thorax":
            local = np.broadcast_to(offset, poses.girdle_mm.shape)
        else:
            anchor = poses.arm.points_mm[:, ANCHORS[p.anchor]]
            segment = BODIES[p.body]
            turned = offset if segment is None else np.einsum("nij,j->ni", poses.arm.frames[:, segment], offset)
            local = anchor + turned + poses.girdle_mm
        out[name] = np.einsum("nij,nj->ni", poses.thorax_R, local) + poses.thorax_o_mm
    return out


def _held_start(poses: SegmentPoses, q_rad: np.ndarray, geometry: ArmGeometry, n: int) -> SegmentPoses:
    """``poses`` after ``n`` frames of its first frame held (the subject still before moving)."""
    if n == 0:
        return poses

    def held(a: np.ndarray) -> np.ndarray:
        return np.concatenate([np.repeat(a[:1], n, axis=0), a])

    arm = forward_kinematics(held(q_rad), geometry)
    return SegmentPoses(held(poses.thorax_R), held(poses.thorax_o_mm), held(poses.girdle_mm), arm)


@dataclass(frozen=True)
class ProtocolTrial:
    """One written trial and its truth."""

    path: Path
    key: tuple[int, int, int]  # (subject, paper task, rep)
    q_rad: np.ndarray  # (n, 7), the chain's true angles
    girdle_mm: np.ndarray  # (n, 3), the shoulder centre's true displacement in the thorax frame


def write_protocol_folder(folder: Path, placements: dict[str, Placement], *, prefix: str,
                          tasks: dict[str, int], subjects: tuple[int, ...] = (1,), reps: int = 1,
                          n_frames: int = 400, noise_mm: float = 0.3, seed: int = 0,
                          geometry: ArmGeometry = SUBJECT_GEOMETRY,
                          static: bool = True, rest_frames: int = 0) -> list[ProtocolTrial]:
    """Write ``<prefix><subject>_<task label>_<rep>.c3d`` trials and ``<prefix><subject>_static.c3d`` (100 Hz, mm).

    Each subject's bones and shoulder are ``geometry`` scaled by a few per cent;
    each trial is :func:`testkit.arm_synthetic.trajectory` (minimum-jerk moves
    between poses inside the joint limits), with Gaussian marker noise
    ``noise_mm``. ``static=False`` writes no static trial; ``rest_frames`` starts each trial with the
    subject still that long (the first frame's pose, thorax and girdle held), a still window a marker
    model can be built from. Returns the trials with their true angles.
    """
    rng = np.random.default_rng(seed)
    names = tuple(placements)
    written = []
    folder.mkdir(parents=True, exist_ok=True)
    for subject in subjects:
        scale = 1.0 + 0.04 * (subject - 1)
        geo = ArmGeometry(geometry.l_ua_mm * scale, geometry.l_fa_mm * scale, geometry.l_hand_mm,
                          tuple(float(v) * scale for v in geometry.shoulder_mm))
        static_q = np.tile(STATIC_Q_RAD, (60, 1))
        still = place_markers(placements, segment_poses(static_q, geo, None))
        noisy = np.stack([still[n] for n in names], axis=1) + rng.normal(0.0, noise_mm, (60, len(names), 3))
        if static:  # the noise is drawn all the same: the same seed gives the same trials without static trials
            write_c3d(folder / f"{prefix}{subject:02d}_static.c3d", 100.0, names, noisy)
        for label, task in tasks.items():
            for rep in range(1, reps + 1):
                q = trajectory(rng, n_frames)
                poses = _held_start(segment_poses(q, geo, rng), q, geo, rest_frames)
                q = np.vstack([np.repeat(q[:1], rest_frames, axis=0), q])
                lab = place_markers(placements, poses)
                markers = np.stack([lab[n] for n in names], axis=1)
                markers = markers + rng.normal(0.0, noise_mm, markers.shape)
                path = folder / f"{prefix}{subject:02d}_{label}_{rep}.c3d"
                write_c3d(path, 100.0, names, markers)
                written.append(ProtocolTrial(path, (subject, task, rep), q, poses.girdle_mm))
    return written

