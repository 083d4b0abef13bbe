"""A synthetic skin-cluster lab: C3D recordings of the synthetic arm under a cluster marker-set file.

The arm is the core model's (:class:`~pipeline.core.markers.models.RigidSupportMarkerModel`
with a subject's parameters): its 6 + 6 + 4 support markers play the upper-arm,
forearm and hand clusters. A sternum marker and two level acromion clusters of 3
form the trunk (``sternum_acromions``); the landmarks sit where the cluster model
(:mod:`pipeline.core.markers.clusters`) reads the joint centres from: the greater
tubercle ``shoulder_inset_mm`` lateral of the shoulder centre, the epicondyles
either side of the elbow on the elbow axis, the styloids either side of the wrist.
Each trial starts with the subject still (upright, the arm at rest, wrist angles
q6 = q7 = 0 as the cluster model's static pose assumes), then moves while the trunk
sways; the static trial is the subject still in another pose. Every file holds the
landmarks, so a set without ``files.static`` can build its model from a trial's
still start.

The files are in the project's frame (Z up, Y forward, mm);
:func:`testkit.recordings.rewrite_folder` writes them again as a lab whose axes
are another way round (a Y-up camera system) would have written the same movement.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core.arm.chain import axis_rotation, forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.markers.models import NOMINAL_PARAMS, SUPPORTS, RigidSupportMarkerModel
from pipeline.stages.synth.formats import write_c3d

RATE_HZ = 100.0
HAND_LENGTH_MM = 80.0
SHOULDER_INSET_MM = 25.0
TASKS = {"reach": 9, "drink": 12}
#: Trunk markers in the trunk's frame (x right, y forward, z up; origin the chest plate's): the sternum on the
#: upper sternum, the acromion clusters level, above and behind it.
STERNUM_MM = np.array([0.0, 40.0, 120.0])
ACROMION_MM = np.array([[0.0, -20.0, 0.0], [-20.0, 15.0, 0.0], [20.0, 15.0, 0.0]])
LEFT_ACROMION_MM = ACROMION_MM + [-170.0, -60.0, 160.0]
RIGHT_ACROMION_MM = ACROMION_MM * [-1.0, 1.0, 1.0] + [170.0, -60.0, 160.0]
LANDMARKS = {"greater_tubercle": "RGT", "lateral_epicondyle": "RLE", "medial_epicondyle": "RME",
             "radial_styloid": "RRS", "ulnar_styloid": "RUS"}
TRUNK = ("STRN", "LSHO1", "LSHO2", "LSHO3", "RSHO1", "RSHO2", "RSHO3")
ARM = RigidSupportMarkerModel(hand_length_mm=HAND_LENGTH_MM)
#: Every file's labels: the clusters (the synthetic supports' names), the trunk, the landmarks.
LABELS = (*ARM.marker_names, *TRUNK, *LANDMARKS.values())
#: Still poses: the static trial's, and the rest that starts every trial (q6 = q7 = 0).
STATIC_Q = np.array([0.25, -0.2, 0.15, 0.7, 0.3, 0.0, 0.0])
REST_Q = np.array([-0.9, 0.1, -0.2, 1.2, -0.3, 0.0, 0.0])


def markerset_doc(*, static: bool = True, lab: dict[str, str] | None = None) -> dict[str, Any]:
    """The lab's marker-set file as data (``yaml.safe_dump`` it): clusters, sternum and acromions, landmarks."""
    names = iter(ARM.marker_names)
    sizes = {s: len(ARM.layouts_mm[s]) for s in SUPPORTS}
    files = {"trial": r"^P(?P<subject>\d+)_(?P<task>[a-z]+)_(?P<rep>\d+)\.c3d$"}
    if static:
        files["static"] = r"^P(?P<subject>\d+)_static\.c3d$"
    doc: dict[str, Any] = {
        "name": "cluster_lab", "description": "synthetic skin clusters (testkit/cluster_lab.py)",
        "files": files, "tasks": dict(TASKS),
        "trunk": {"kind": "sternum_acromions", "sternum": TRUNK[0], "left_acromion": list(TRUNK[1:4]),
                  "right_acromion": list(TRUNK[4:7])},
        "segments": {s: {"markers": [next(names) for _ in range(sizes[s])]} for s in SUPPORTS},
        "landmarks": dict(LANDMARKS),
        "model": {"kind": "cluster", "shoulder_inset_mm": SHOULDER_INSET_MM},
    }
    if lab is not None:
        doc["lab"] = dict(lab)
    return doc


def _chest_frame_markers(q: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Every label (n, len(LABELS), 3) in the trunk's frame at poses ``q`` (n, 7)."""
    arm = ARM.predict(q, params)
    pose = forward_kinematics(q, ArmGeometry(params[0], params[1], HAND_LENGTH_MM, tuple(params[2:5])))
    shoulder, elbow, wrist = pose.points_mm[:, 0], pose.points_mm[:, 1], pose.points_mm[:, 2]
    elbow_axis, styloid_axis = pose.frames[:, 0, :, 2], pose.frames[:, 1, :, 2]
    n = len(q)
    trunk = np.broadcast_to(np.vstack([STERNUM_MM, LEFT_ACROMION_MM, RIGHT_ACROMION_MM]), (n, len(TRUNK), 3))
    landmarks = np.stack([shoulder + [SHOULDER_INSET_MM, 0.0, 0.0], elbow + 35.0 * elbow_axis,
                          elbow - 35.0 * elbow_axis, wrist + 25.0 * styloid_axis, wrist - 25.0 * styloid_axis], axis=1)
    return np.concatenate([arm, trunk, landmarks], axis=1)


def _in_lab(points: np.ndarray, heading: float, sway: np.ndarray, rng: np.random.Generator,
            noise_mm: float) -> np.ndarray:
    """Trunk-frame points (n, m, 3) placed in a Z-up lab: turned by ``heading`` and the sway (n, 2: turn, lean)."""
    R = np.array([axis_rotation(2, heading + a) @ axis_rotation(0, b) for a, b in sway])
    o = np.array([1000.0, 500.0, 1200.0]) + 15.0 * sway[:, :1] * [1.0, 0.5, 0.2] / 0.1
    lab = np.einsum("nij,nmj->nmi", R, points) + o[:, None]
    return lab + rng.normal(0.0, noise_mm, lab.shape)


def _trial_q(rng: np.random.Generator, n_rest: int, n_move: int) -> np.ndarray:
    goal = REST_Q + rng.uniform(-0.5, 0.5, 7) * [1.0, 1.0, 1.0, 0.8, 1.0, 0.0, 0.0]
    # The wrist bends far from q6 = q7 = 0: only there do the forearm's and the hand's cluster angles about
    # their long axes part from pronation (q5), to second order in the wrist angles, so calibration can tell
    # them apart.
    goal[5:] = rng.choice([-1.0, 1.0], 2) * [0.9, 0.5]
    s = np.linspace(0.0, 1.0, n_move)[:, None]
    there = REST_Q + (goal - REST_Q) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return np.vstack([np.repeat(REST_Q[None], n_rest, axis=0), there])


def write_cluster_lab(folder: Path, *, subjects: tuple[int, ...] = (1,), reps: int = 1, static: bool = True,
                      noise_mm: float = 0.2, n_rest: int = 150, n_move: int = 250, seed: int = 0,
                      truth: dict[tuple[int, int, int], np.ndarray] | None = None) -> Path:
    """Write the lab's recordings (C3D, 100 Hz, mm, the project's frame: Z up, Y forward) into ``folder``;
    returns it.

    Parameters
    ----------
    subjects, reps
        ``P<s>_<task>_<r>.c3d`` for every subject, task of :data:`TASKS` and rep; ``P<s>_static.c3d`` too when
        ``static``.
    noise_mm : float
        Camera noise, per coordinate.
    n_rest, n_move : int
        Frames of each trial's still start and of its movement.
    seed : int
        The same seed gives the same movement with or without static trials.
    truth : dict, optional
        Filled with each trial's true joint angles (n, 7), by (subject, paper task, rep).
    """
    folder.mkdir(parents=True, exist_ok=True)
    for subject in subjects:
        # One generator per subject and per recording: a lab without static trials has the same trials.
        rng = np.random.default_rng([seed, subject])
        params = NOMINAL_PARAMS + rng.uniform(-1.0, 1.0, 14) * [15, 12, 10, 10, 10, 8, 0.2, 6, 8, 0.2, 4, 4, 0.15, 3]
        heading = rng.uniform(-0.5, 0.5)
        recordings: dict[str, np.ndarray] = {}
        if static:
            n = 150
            recordings[f"P{subject:02d}_static.c3d"] = _in_lab(
                _chest_frame_markers(np.repeat(STATIC_Q[None], n, axis=0), params), heading, np.zeros((n, 2)),
                np.random.default_rng([seed, subject, 0]), noise_mm)
        for label in TASKS:
            for rep in range(1, reps + 1):
                trial_rng = np.random.default_rng([seed, subject, TASKS[label], rep])
                q = _trial_q(trial_rng, n_rest, n_move)
                if truth is not None:
                    truth[(subject, TASKS[label], rep)] = q
                t = np.arange(len(q)) / RATE_HZ
                ramp = np.clip((np.arange(len(q)) - n_rest) / n_move, 0.0, 1.0)[:, None]
                sway = ramp * np.column_stack([0.1 * np.sin(0.9 * t), 0.05 * np.sin(0.6 * t)])
                recordings[f"P{subject:02d}_{label}_{rep}.c3d"] = _in_lab(_chest_frame_markers(q, params), heading,
                                                                          sway, trial_rng, noise_mm)
        for name, lab_mm in recordings.items():
            write_c3d(folder / name, RATE_HZ, LABELS, lab_mm)
    return folder
