"""A lab's marker set as data: ``conf/markerset/<name>.yaml``, its typed schema and its loader.

A marker-set file says everything the recorded-data importer and the marker
model need to know about a lab's markers and files, so that a lab brings its
data with one YAML file and ``dataset.recorded_dir`` instead of Python:

``name``, ``description``
    The set's name (the raw manifest's ``marker_set.name``) and a line of text.
``files``
    How a file name maps to a trial: ``trial`` a regular expression with the
    named groups ``subject``, ``task`` and ``rep`` (``subject`` and ``rep``
    digits; ``task`` any text, looked up in ``tasks``), matched against the
    file name (not its folder); ``static`` the same for the static trial
    (group ``subject``), optional: without it a cluster model is built from
    the stillest window of each subject's trials, which must then hold the
    landmarks too (``dataset.posture``, :mod:`pipeline.stages.synth.importer`);
    ``keep`` a mapping
    ``group: value`` that a trial's other named groups must have (e.g.
    ``side: R``: the other side's files are skipped, not errors);
    ``ignore`` expressions of file names that are not recordings (e.g. a
    database's angle files). Every ``.c3d`` / ``.trc`` / ``.csv`` file under
    ``dataset.recorded_dir`` (searched recursively) must match one of them.
``tasks``
    The task map: recorded task label (the ``task`` group's text) -> the task
    it is. A task of the paper's Table 5 is ``label: id`` or ``label: {task:
    id, label: text}`` (id 1-30; it keeps Table 5's class, ``text`` names it
    in reports). A lab's own task is ``label: {id: n, name: text, class:
    c}``: ``n`` an integer 31-127 (1-30 are Table 5's: a clash is refused,
    write ``{task: n}`` to mean the paper's task), ``c`` a class name of
    the lab's choosing (letters, digits, ``_``, ``-``; a Table 5 class name
    puts it in that class) or ``null`` / ``none`` / absent for no class (such a
    task is grouped alone: never pooled with other tasks as a class). A trial
    whose label is not in the map is an error; two labels for one id too.
``trunk``
    The trunk reference, whose frame is the arm's base frame:
    ``kind: plate`` a rigid plate, ``markers`` and their ``layout_mm`` in the
    plate's frame (x right, y forward, z up, origin at the base frame's
    origin); ``kind: sternum_acromions`` a sternum marker ``sternum`` and two
    acromion clusters ``left_acromion``, ``right_acromion`` (the frame is
    built from the static trial: :mod:`pipeline.core.markers.clusters`);
    ``kind: isb_thorax`` the ISB thorax (Wu et al. 2005) of the markers
    ``ij`` (incisura jugularis), ``px`` (processus xiphoideus), ``c7`` and
    ``t8`` (spinous processes), its axes mapped onto the project's
    (:func:`pipeline.core.markers.clusters.isb_thorax_frame`), and
    optionally ``acromion``: the arm-side acromion marker (or a cluster of
    at least 3), tracked beside the thorax, not fitted with it, that a
    moving shoulder follows.
``segments``
    ``upper_arm``, ``forearm``, ``hand``: each one's ``markers`` and, for
    rigid supports, their ``layout_mm`` in the support's frame. A cluster
    model takes one marker or more per segment (the chain fixes each
    segment's pose), three or more with ``functional_joints``.
``extra_markers``
    Markers imported into the raw dataset but not used by the model (e.g.
    finger markers).
``landmarks``
    Static-trial anatomical landmarks that give the joint centres (cluster
    model): ``greater_tubercle`` or, where none is marked, ``acromion``
    (shoulder), ``lateral_epicondyle`` and ``medial_epicondyle`` (elbow; the
    medial one may be absent: the elbow is then found from the lateral one,
    ``model.elbow_inset_mm``), ``radial_styloid`` and ``ulnar_styloid`` (wrist).
    A landmark may be a trunk or segment marker too (ISB and Plug-in Gait
    sets track their epicondyles, styloids and acromion in every trial).
``model``
    The marker model and its options: ``kind: rigid_support`` (the paper's
    14 parameters with known layouts; ``nominal`` the first estimate of the
    14 parameters, :data:`~pipeline.core.markers.models.PARAM_NAMES`) or ``kind:
    cluster`` (layouts and first estimates measured in each subject's static
    trial; ``shoulder_inset_mm`` the medial distance from the greater
    tubercle to the shoulder centre; ``acromion_inset_mm``, default 50: the
    distance below the acromion landmark of the shoulder centre;
    ``elbow_inset_mm``, default 35: the medial distance from the lateral
    epicondyle marker to the elbow centre, used without a medial epicondyle
    (about half the elbow's width plus the marker's radius);
    ``moving_shoulder``, default false: the shoulder centre follows the
    arm-side acromion (``trunk.right_acromion``, or an ISB thorax's
    ``trunk.acromion``: a cluster of at least 3 or one marker) frame by
    frame, a translation of the chain's base, :mod:`pipeline.core.markers.shoulder`;
    ``functional_joints``, default false: the shoulder, elbow and wrist centres
    are the points the clusters' recorded motion shows them to turn about,
    starting from the landmark estimates, :mod:`pipeline.core.markers.functional_joints`).
    Options of a model belong here.

``lab``
    The lab's axes (:mod:`pipeline.core.markers.lab_axes`): ``up``, one of
    ``+x``, ``-x``, ``+y``, ``-y``, ``+z`` (the default), ``-z``, the lab
    axis that points up (``+y`` for OpenSim), and
    ``forward``, one of the four axes perpendicular to it, which way the
    stored lab frame's y points (optional: the trunk markers give the
    trunk's heading, so it changes no angle; default
    :func:`~pipeline.core.markers.lab_axes.default_forward`). The importer
    turns the recordings into the project's frame (z up) and checks each
    subject's still posture against ``up``.

Every label is a marker name as the recordings spell it (a C3D's
``Subject:`` prefix is stripped by the reader). A label names one marker on
one body (the trunk reference, each acromion, a segment, or the extra
markers) and may also be a landmark; the same label twice in one list, on
two bodies, for two landmarks, or for two of an ISB thorax's four markers
is refused (each would make a frame or a joint centre degenerate). Errors are
:class:`~pipeline.core.vocabulary.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml

from pipeline.config.yaml_text import parse_yaml
from pipeline.core.markers.clusters import ClusterMarkerSet, cluster_model_from_static, isb_thorax_frame
from pipeline.core.markers.lab_axes import AXES, DEFAULT_UP, lab_rotation, plate_long_axis, sternum_acromions_long_axis
from pipeline.core.markers.models import NOMINAL_PARAMS, PARAM_NAMES, SUPPORTS, RigidSupportMarkerModel
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.core.vocabulary.tasks import CLASS_NAME, TASK_ID_RANGE, TASKS, TaskInfo, TaskTable
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray

#: Where ``dataset.markerset=<name>`` looks for ``<name>.yaml``.
MARKERSET_DIR = Path(__file__).resolve().parents[3] / "conf" / "markerset"
#: Extensions of the files the importer considers recordings (the readers' formats).
RECORDING_SUFFIXES = (".csv", ".c3d", ".trc")
#: The landmark roles a cluster model needs (static trial), in this order.
LANDMARK_ROLES = ("greater_tubercle", "acromion", "lateral_epicondyle", "medial_epicondyle", "radial_styloid",
                  "ulnar_styloid")
#: The ISB thorax's markers (``trunk`` keys of ``kind: isb_thorax``), in the order the frame takes them.
ISB_THORAX_KEYS = ("ij", "px", "c7", "t8")
TOP_KEYS = ("name", "description", "files", "tasks", "trunk", "segments", "extra_markers", "landmarks", "model",
            "lab")


class TrunkKind(StrEnum):
    """How the trunk reference frame is measured."""

    plate = "plate"  # a rigid plate of known layout (the paper's chest plate)
    sternum_acromions = "sternum_acromions"  # a sternum marker and two acromion clusters (static trial)
    isb_thorax = "isb_thorax"  # IJ, PX, C7, T8: the ISB thorax frame (static trial), an acromion beside it


class ModelKind(StrEnum):
    """Which marker model the set plugs into."""

    rigid_support = "rigid_support"  # known support layouts, nominal 14 parameters (pipeline.core.markers.models)
    cluster = "cluster"  # skin clusters, layouts from each subject's static trial (pipeline.core.markers.clusters)


@dataclass(frozen=True)
class TrunkReference:
    """The markers whose rigid fit gives the base frame.

    Attributes
    ----------
    kind : TrunkKind
    markers : tuple of str
        Plate markers (``plate``), the sternum then the left and the right acromion cluster
        (``sternum_acromions``), or IJ, PX, C7, T8 then the acromion (``isb_thorax``).
    layout_mm : array, shape (len(markers), 3), or None
        Plate layout in the base frame, mm (``plate`` only; otherwise measured in the static trial).
    sternum : str or None
    left_acromion, right_acromion : tuple of str
    thorax : tuple of str
        ``isb_thorax``: IJ, PX, C7, T8 (:data:`ISB_THORAX_KEYS` order).
    acromion : tuple of str
        ``isb_thorax``: the arm-side acromion marker (or cluster), none if not given.
    """

    kind: TrunkKind
    markers: tuple[str, ...]
    layout_mm: FloatArray | None = None
    sternum: str | None = None
    left_acromion: tuple[str, ...] = ()
    right_acromion: tuple[str, ...] = ()
    thorax: tuple[str, ...] = ()
    acromion: tuple[str, ...] = ()

    @property
    def arm_side_acromion(self) -> tuple[str, ...]:
        """The markers a moving shoulder follows: ``right_acromion``, or an ISB thorax's ``acromion``."""
        return self.acromion if self.kind == TrunkKind.isb_thorax else self.right_acromion


@dataclass(frozen=True)
class Segment:
    """One segment's support or cluster: its markers and, for a rigid support, their layout (mm)."""

    markers: tuple[str, ...]
    layout_mm: FloatArray | None = None


@dataclass(frozen=True)
class FilePatterns:
    """How file names map to trials (module docstring, ``files``)."""

    trial: re.Pattern[str]
    static: re.Pattern[str] | None = None
    keep: dict[str, str] = field(default_factory=dict)
    ignore: tuple[re.Pattern[str], ...] = ()


@dataclass(frozen=True)
class TaskMapping:
    """A recorded task label's task: a Table 5 id, or a lab's own id; its description and class.

    Attributes
    ----------
    task : int
        The task id the trials get (1-30: Table 5's; else the lab's own).
    label : str
        Its description in reports (Table 5's text unless the map gives one; a lab task's ``name``).
    task_class : str or None
        Table 5's class of a paper task, the lab's class (or None) of its own.
    """

    task: int
    label: str
    task_class: str | None = None

    @property
    def paper(self) -> bool:
        """Whether this is one of Table 5's tasks."""
        return self.task in TASKS

    def to_dict(self) -> dict[str, Any]:
        """The map entry as the marker-set file writes it (:meth:`_Parser.tasks` reads it back)."""
        if self.paper:
            return {"task": self.task, "label": self.label}
        return {"id": self.task, "name": self.label, "class": self.task_class}


@dataclass(frozen=True)
class ModelOptions:
    """The marker model and its options (module docstring, ``model``).

    Attributes
    ----------
    kind : ModelKind
    nominal_params : array, shape (14,)
        ``rigid_support``: first estimate of the 14 parameters (PARAM_NAMES order).
    shoulder_inset_mm : float
        ``cluster``: medial distance from the greater tubercle to the shoulder centre, mm.
    acromion_inset_mm : float
        ``cluster``: distance of the shoulder centre below the acromion landmark (no greater tubercle), mm.
    elbow_inset_mm : float
        ``cluster``: medial distance from the lateral epicondyle to the elbow centre (no medial epicondyle), mm.
    moving_shoulder : bool
        ``cluster``: the shoulder centre follows the trunk's arm-side acromion (cluster or one marker)
        frame by frame (:attr:`pipeline.core.markers.clusters.ClusterMarkerSet.moving_shoulder`).
    functional_joints : bool
        ``cluster``: the shoulder, elbow and wrist centres come from the subject's recorded motion
        (:mod:`pipeline.core.markers.functional_joints`), the landmarks giving only the first guess.
    """

    kind: ModelKind
    nominal_params: FloatArray | None = None
    shoulder_inset_mm: float = 25.0
    moving_shoulder: bool = False
    functional_joints: bool = False
    acromion_inset_mm: float = 50.0
    elbow_inset_mm: float = 35.0


@dataclass(frozen=True)
class LabAxes:
    """The lab's axes (module docstring, ``lab``): its up axis and, if given, its forward axis (:data:`AXES` names)."""

    up: str = DEFAULT_UP
    forward: str | None = None

    @property
    def rotation(self) -> FloatArray:
        """Lab to project frame, (3, 3), det +1 (:func:`~pipeline.core.markers.lab_axes.lab_rotation`)."""
        return lab_rotation(self.up, self.forward)

    @property
    def declared(self) -> bool:
        """Whether the file says anything other than the default (z up, the project's frame)."""
        return self.up != DEFAULT_UP or self.forward is not None

    def to_dict(self) -> dict[str, str]:
        """The block as the marker-set file writes it (``forward`` only if given)."""
        return {"up": self.up} | ({"forward": self.forward} if self.forward is not None else {})


@dataclass(frozen=True)
class TrialFile:
    """What a recording's file name says: a trial (task and rep set) or a static trial (task = rep = 0)."""

    subject: int
    task: int
    rep: int

    @property
    def key(self) -> TrialKey:
        return TrialKey(self.subject, self.task, self.rep)


@dataclass(frozen=True)
class MarkerSet:
    """A validated marker-set file (module docstring); build with :func:`load_markerset` or :meth:`from_dict`.

    Attributes
    ----------
    source : str
        The file it came from, named in every error.
    """

    name: str
    description: str
    source: str
    files: FilePatterns
    tasks: dict[str, TaskMapping]
    trunk: TrunkReference
    segments: dict[str, Segment]
    extra_markers: tuple[str, ...]
    landmarks: dict[str, str]
    model: ModelOptions
    lab: LabAxes = field(default_factory=LabAxes)

    # --- labels --------------------------------------------------------------------------------------------

    @property
    def model_markers(self) -> tuple[str, ...]:
        """The arm markers of the marker model, segment by segment (upper arm, forearm, hand)."""
        return tuple(n for s in SUPPORTS for n in self.segments[s].markers)

    @property
    def arm_markers(self) -> tuple[str, ...]:
        """The arm markers the raw dataset holds: the model's, then the extra markers."""
        return self.model_markers + self.extra_markers

    @property
    def trunk_markers(self) -> tuple[str, ...]:
        """The trunk reference's markers (:attr:`TrunkReference.markers`)."""
        return self.trunk.markers

    @property
    def trial_markers(self) -> tuple[str, ...]:
        """Every label a movement trial must hold, in the raw dataset's order."""
        return self.arm_markers + self.trunk_markers

    @property
    def static_markers(self) -> tuple[str, ...]:
        """Every label a static trial must hold: the trial's, then the landmarks that are not among them."""
        landmarks = (self.landmarks[r] for r in LANDMARK_ROLES if r in self.landmarks)
        return tuple(dict.fromkeys((*self.trial_markers, *landmarks)))

    @property
    def needs_static(self) -> bool:
        """Whether the marker model is built from each subject's still posture (its static trial if
        ``files.static`` is given, else the stillest window of its trials)."""
        return self.model.kind == ModelKind.cluster

    def key_of(self, label: str) -> str:
        """The marker-set file's key that names ``label`` (for error messages)."""
        for s in SUPPORTS:
            if label in self.segments[s].markers:
                return f"segments.{s}.markers"
        if label in self.extra_markers:
            return "extra_markers"
        if self.trunk.kind == TrunkKind.plate and label in self.trunk.markers:
            return "trunk.markers"
        if label in self.trunk.thorax:
            return f"trunk.{ISB_THORAX_KEYS[self.trunk.thorax.index(label)]}"
        for key in ("left_acromion", "right_acromion", "acromion"):
            if label in getattr(self.trunk, key):
                return f"trunk.{key}"
        if label == self.trunk.sternum:
            return "trunk.sternum"
        for role, name in self.landmarks.items():
            if name == label:
                return f"landmarks.{role}"
        return "?"

    def describe_missing(self, labels: list[str]) -> str:
        """``RUAR3 (segments.upper_arm.markers), RGTH (landmarks.greater_tubercle)`` for error messages."""
        return ", ".join(f"{n} ({self.key_of(n)})" for n in labels)

    # --- files ---------------------------------------------------------------------------------------------

    def parse_name(self, name: str) -> TrialFile | str | None:
        """What a file name says under ``files``.

        Returns
        -------
        TrialFile
            A trial (subject, task id, rep) or a static trial (task = rep = 0).
        str
            Why a file that looks like a trial is not one: ``"skipped"`` (a
            ``keep`` group has another value: not an error) or a reason the
            name does not work (an unmapped task label).
        None
            The name matches no pattern and no ``ignore`` expression.
        """
        m = self.files.trial.match(name)
        if m:
            groups = m.groupdict()
            if any(groups.get(g) != v for g, v in self.files.keep.items()):
                return "skipped"
            label = groups["task"]
            if label not in self.tasks:
                return f"task label {label!r} is not in the task map (tasks: {sorted(self.tasks)})"
            return TrialFile(int(groups["subject"]), self.tasks[label].task, int(groups["rep"]))
        if self.files.static is not None:
            m = self.files.static.match(name)
            if m:
                return TrialFile(int(m["subject"]), 0, 0)
        if any(p.search(name) for p in self.files.ignore):
            return "skipped"
        return None

    def task_label(self, task: int) -> str:
        """The description of a task this set records."""
        for mapping in self.tasks.values():
            if mapping.task == task:
                return mapping.label
        raise KeyError(task)

    @property
    def paper_tasks(self) -> list[int]:
        """The task ids this set records (Table 5's and the lab's own), sorted."""
        return sorted(m.task for m in self.tasks.values())

    @property
    def task_table(self) -> TaskTable:
        """The tasks this set records, by id: names and classes as the task map gives them."""
        return TaskTable(tuple(TaskInfo(m.task, m.label, m.task_class)
                               for m in sorted(self.tasks.values(), key=lambda m: m.task)))

    # --- the marker model ----------------------------------------------------------------------------------

    def cluster_set(self) -> ClusterMarkerSet:
        """The set as a :class:`~pipeline.core.markers.clusters.ClusterMarkerSet` (``cluster`` model).

        A per-set option of the cluster model (e.g. a moving shoulder) is read
        from :attr:`model` and passed on here.
        """
        return ClusterMarkerSet(
            name=self.name,
            clusters={s: self.segments[s].markers for s in SUPPORTS},
            sternum=str(self.trunk.sternum),
            left_shoulder=self.trunk.left_acromion,
            right_shoulder=self.trunk.arm_side_acromion,
            **{role: self.landmarks.get(role) for role in LANDMARK_ROLES},  # type: ignore[arg-type]
            moving_shoulder=self.model.moving_shoulder,
            thorax=self.trunk.thorax,
            acromion_inset_mm=self.model.acromion_inset_mm,
            elbow_inset_mm=self.model.elbow_inset_mm,
        )

    def marker_model(self, hand_length_mm: float, static_lab_mm: dict[str, FloatArray] | None = None,
                     centres_mm: dict[str, FloatArray] | None = None) -> RigidSupportMarkerModel:
        """The subject's marker model.

        Parameters
        ----------
        hand_length_mm : float
            Wrist to hand centre (not calibrated).
        static_lab_mm : dict of str to array, shape (3,), optional
            Mean lab-frame position of every static-trial marker (required by a ``cluster`` model).
        centres_mm : dict of str to array, shape (3,), optional
            ``cluster``: joint centres (``shoulder``, ``elbow``, ``wrist``) in the static trial's trunk frame
            that replace the landmark estimates (functional centres).
        """
        if self.model.kind == ModelKind.rigid_support:
            layouts = {s: self.segments[s].layout_mm for s in SUPPORTS}
            # A rigid_support set has every layout: the parser requires them (and trunk.kind plate).
            assert self.trunk.layout_mm is not None and all(v is not None for v in layouts.values())
            return RigidSupportMarkerModel(
                hand_length_mm=hand_length_mm,
                layouts_mm={s: v for s, v in layouts.items() if v is not None},
                nominal_params=self.model.nominal_params,
                marker_names=self.model_markers,
                reference_names=self.trunk.markers,
                reference_layout_mm=self.trunk.layout_mm,
                marker_set=self.name,
            )
        if static_lab_mm is None:
            raise ValueError(f"{self.source}: a cluster marker model needs the subject's static trial")
        return cluster_model_from_static(static_lab_mm, self.cluster_set(), hand_length_mm=hand_length_mm,
                                         shoulder_inset_mm=self.model.shoulder_inset_mm, centres_mm=centres_mm)

    # --- the lab's axes ------------------------------------------------------------------------------------

    def trunk_long_axis(self, posture_mm: dict[str, FloatArray]) -> FloatArray:
        """The trunk's long axis (3,), in the frame of ``posture_mm`` (each trunk marker's position, mm).

        A ``plate``: the z axis of its layout's rigid fit; ``sternum_acromions``: the normal of the
        sternum and acromion markers' plane, up side
        (:func:`~pipeline.core.markers.lab_axes.sternum_acromions_long_axis`); ``isb_thorax``: ISB's
        thorax Y, from the PX/T8 midpoint to the IJ/C7 midpoint
        (:func:`~pipeline.core.markers.clusters.isb_thorax_frame`). The import checks it against
        :attr:`lab` ``.up``.
        """
        t = self.trunk
        if t.kind == TrunkKind.plate:
            assert t.layout_mm is not None  # the parser requires a plate's layout
            return plate_long_axis(np.array([posture_mm[n] for n in t.markers]), t.layout_mm)
        if t.kind == TrunkKind.sternum_acromions:
            return sternum_acromions_long_axis(posture_mm[str(t.sternum)],
                                               np.array([posture_mm[n] for n in t.left_acromion]),
                                               np.array([posture_mm[n] for n in t.right_acromion]))
        if t.kind == TrunkKind.isb_thorax:
            R, _ = isb_thorax_frame(*(np.asarray(posture_mm[n], dtype=float) for n in t.thorax))
            return np.asarray(R[:, 2])
        raise ValueError(f"{self.source}: trunk.kind {t.kind}: no rule for the trunk's long axis")

    # --- (de)serialisation ---------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The set as plain data (the raw manifest's ``marker_set``); :meth:`from_dict` reads it back."""
        trunk: dict[str, Any] = {"kind": str(self.trunk.kind)}
        if self.trunk.kind == TrunkKind.plate:
            trunk |= {"markers": list(self.trunk.markers), "layout_mm": np.asarray(self.trunk.layout_mm).tolist()}
        elif self.trunk.kind == TrunkKind.isb_thorax:
            trunk |= dict(zip(ISB_THORAX_KEYS, self.trunk.thorax, strict=True))
            if self.trunk.acromion:
                trunk["acromion"] = list(self.trunk.acromion)
        else:
            trunk |= {"sternum": self.trunk.sternum, "left_acromion": list(self.trunk.left_acromion),
                      "right_acromion": list(self.trunk.right_acromion)}
        segments = {}
        for s in SUPPORTS:
            seg = self.segments[s]
            segments[s] = {"markers": list(seg.markers)}
            if seg.layout_mm is not None:
                segments[s]["layout_mm"] = np.asarray(seg.layout_mm).tolist()
        model: dict[str, Any] = {"kind": str(self.model.kind)}
        if self.model.kind == ModelKind.rigid_support:
            model["nominal"] = dict(zip(PARAM_NAMES, np.asarray(self.model.nominal_params).tolist(), strict=True))
        else:
            model["shoulder_inset_mm"] = self.model.shoulder_inset_mm
            model["moving_shoulder"] = self.model.moving_shoulder
            model["functional_joints"] = self.model.functional_joints
            if self.trunk.acromion or "acromion" in self.landmarks:
                model["acromion_inset_mm"] = self.model.acromion_inset_mm
            if "medial_epicondyle" not in self.landmarks:
                model["elbow_inset_mm"] = self.model.elbow_inset_mm
        files: dict[str, Any] = {"trial": self.files.trial.pattern, "keep": dict(self.files.keep),
                                 "ignore": [p.pattern for p in self.files.ignore]}
        if self.files.static is not None:
            files["static"] = self.files.static.pattern
        # The default lab (z up) is left out, so a set that does not declare one keeps its dataset key.
        lab = {"lab": self.lab.to_dict()} if self.lab.declared else {}
        return {
            "name": self.name, "description": self.description, "files": files,
            "tasks": {k: v.to_dict() for k, v in self.tasks.items()},
            "trunk": trunk, "segments": segments, "extra_markers": list(self.extra_markers),
            "landmarks": dict(self.landmarks), "model": model, **lab,
        }

    @classmethod
    def from_dict(cls, data: Any, source: str) -> MarkerSet:
        """Validate plain data (a parsed marker-set file) into a :class:`MarkerSet`.

        Raises
        ------
        ConfigError
            ``<source>: <key>: <what is wrong>`` for the first problem found.
        """
        return _Parser(source).markerset(data)


# --- the loader ---------------------------------------------------------------------------------------------


def markerset_path(value: str, root: Path) -> Path:
    """The file ``dataset.markerset`` names: ``<name>`` is ``conf/markerset/<name>.yaml``, else a path.

    Raises
    ------
    ConfigError
        Naming ``dataset.markerset`` and the sets shipped, when no such file exists.
    """
    if "/" in value or value.endswith((".yaml", ".yml")):
        path = Path(value).expanduser()
        path = path if path.is_absolute() else root / path
    else:
        path = MARKERSET_DIR / f"{value}.yaml"
    if not path.is_file():
        shipped = sorted(p.stem for p in MARKERSET_DIR.glob("*.yaml"))
        raise ConfigError(f"dataset.markerset={value!r}: no marker-set file {path} "
                          f"(shipped: {', '.join(shipped)}; or give the path of a .yaml file)")
    return path


def load_markerset(path: Path) -> MarkerSet:
    """Read and validate a marker-set file (module docstring); ConfigError naming the file and the key."""
    path = Path(path)
    try:
        data = parse_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read marker-set file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from exc
    return MarkerSet.from_dict(data, str(path))


class _Parser:
    """Checks one marker-set document key by key; every error names ``source`` and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, what: str) -> NoReturn:
        raise ConfigError(f"{self.source}: {key}: {what}")

    def mapping(self, value: Any, key: str, allowed: tuple[str, ...] | None = None,
                required: tuple[str, ...] = ()) -> dict[Any, Any]:
        if not isinstance(value, dict):
            self.fail(key, f"must be a mapping, got {type(value).__name__} {value!r:.60}")
        if allowed is not None:
            unknown = [k for k in value if k not in allowed]
            if unknown:
                self.fail(key, f"unknown key(s) {unknown} (allowed: {', '.join(allowed)})")
        absent = [k for k in required if k not in value]
        if absent:
            self.fail(key, f"missing key(s) {absent}")
        return value

    def label(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value.strip() or value != value.strip():
            self.fail(key, f"must be a marker label (a non-empty string without surrounding spaces), got {value!r}")
        return value

    def labels(self, value: Any, key: str, minimum: int = 1) -> tuple[str, ...]:
        if not isinstance(value, list) or len(value) < minimum:
            self.fail(key, f"must be a list of at least {minimum} marker label(s), got {value!r:.80}")
        return tuple(self.label(v, f"{key}[{i}]") for i, v in enumerate(value))

    def layout(self, value: Any, key: str, n: int) -> FloatArray:
        try:
            array = np.array(value, dtype=float)
        except (TypeError, ValueError):
            array = np.empty(0)
        if array.shape != (n, 3) or not np.all(np.isfinite(array)):
            self.fail(key, f"must be {n} rows of 3 finite numbers (mm), one per marker, got {value!r:.80}")
        return array

    def regex(self, value: Any, key: str, groups: tuple[str, ...]) -> re.Pattern[str]:
        if not isinstance(value, str) or not value:
            self.fail(key, f"must be a regular expression (a string), got {value!r}")
        try:
            pattern = re.compile(value)
        except re.error as exc:
            self.fail(key, f"is not a valid regular expression ({exc})")
        absent = [g for g in groups if g not in pattern.groupindex]
        if absent:
            self.fail(key, f"needs the named group(s) {', '.join(f'(?P<{g}>...)' for g in absent)}")
        return pattern

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r}")
        return float(value)

    # --- sections ----------------------------------------------------------------------------------------------

    def markerset(self, data: Any) -> MarkerSet:
        doc = self.mapping(data, "(top level)", TOP_KEYS, ("name", "files", "tasks", "trunk", "segments", "model"))
        name = doc["name"]
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            self.fail("name", f"must be a name of letters, digits, '_', '.' or '-', got {name!r}")
        description = doc.get("description", "")
        if not isinstance(description, str):
            self.fail("description", f"must be text, got {description!r}")
        model_kind = self.model_kind(doc["model"])
        trunk = self.trunk(doc["trunk"])
        if model_kind == ModelKind.rigid_support and trunk.kind != TrunkKind.plate:
            self.fail("model.kind", "rigid_support needs trunk.kind: plate (a trunk reference of known layout)")
        if model_kind == ModelKind.cluster and trunk.kind == TrunkKind.plate:
            self.fail("model.kind", "cluster needs trunk.kind: sternum_acromions or isb_thorax (the trunk frames of "
                                    "pipeline/core/markers/clusters.py)")
        segments = self.segments(doc["segments"], model_kind)
        extras = self.labels(doc["extra_markers"], "extra_markers", 0) if doc.get("extra_markers") is not None else ()
        landmarks = self.landmarks(doc.get("landmarks"), model_kind)
        model = self.model(doc["model"], model_kind)
        files = self.files(doc["files"])
        tasks = self.tasks(doc["tasks"])
        if model_kind == ModelKind.cluster:
            self.cluster_options(model, trunk, segments, landmarks)
        self.label_roles(trunk, segments, extras, landmarks)
        return MarkerSet(name=name, description=description, source=self.source, files=files, tasks=tasks,
                         trunk=trunk, segments=segments, extra_markers=extras, landmarks=landmarks, model=model,
                         lab=self.lab(doc.get("lab")))

    def lab(self, value: Any) -> LabAxes:
        if value is None:
            return LabAxes()
        doc = self.mapping(value, "lab", ("up", "forward"))
        axes = {}
        for key in ("up", "forward"):
            given = doc.get(key)
            if given is None:
                continue
            # YAML reads an unquoted +z as the text '+z'; a bare x, or a number, is not an axis name.
            if given not in AXES:
                self.fail(f"lab.{key}", f"must be one of {', '.join(AXES)} (a sign and a lab axis), got {given!r}")
            axes[key] = str(given)
        up = axes.get("up", DEFAULT_UP)
        forward = axes.get("forward")
        if forward is not None and forward[1] == up[1]:
            what = "is lab.up itself" if forward == up else "is the opposite of lab.up"
            self.fail("lab.forward", f"{forward!r} {what} ({up!r}): forward must be perpendicular to up, "
                                     f"one of {', '.join(a for a in AXES if a[1] != up[1])}")
        return LabAxes(up=up, forward=forward)

    def label_roles(self, trunk: TrunkReference, segments: dict[str, Segment], extras: tuple[str, ...],
                    landmarks: dict[str, str]) -> None:
        """One label, one marker: refuse a label twice in one list, on two bodies, or for two landmarks.

        A landmark may share its label with a trunk or segment marker (one
        marker in two roles); everything else would give one marker two
        places or make a frame degenerate (two of the ISB thorax's four, the
        two acromion clusters, the two epicondyles or styloids).
        """
        bodies: list[tuple[str, tuple[str, ...]]] = []
        if trunk.kind == TrunkKind.plate:
            bodies.append(("trunk.markers", trunk.markers))
        elif trunk.kind == TrunkKind.sternum_acromions:
            bodies += [("trunk.sternum", (str(trunk.sternum),)), ("trunk.left_acromion", trunk.left_acromion),
                       ("trunk.right_acromion", trunk.right_acromion)]
        else:
            bodies += [(f"trunk.{k}", (n,)) for k, n in zip(ISB_THORAX_KEYS, trunk.thorax, strict=True)]
            bodies.append(("trunk.acromion", trunk.acromion))
        bodies += [(f"segments.{s}.markers", segments[s].markers) for s in SUPPORTS]
        bodies.append(("extra_markers", extras))
        owner: dict[str, str] = {}
        for key, names in bodies:
            twice = sorted(n for n, c in Counter(names).items() if c > 1)
            if twice:
                self.fail(key, f"label(s) {twice} named more than once in one list (one marker, one place)")
            for n in names:
                if n in owner:
                    self.fail(key, f"label {n!r} is also {owner[n]}: a marker sits on one body (only a landmark "
                                   "may share a label with a trunk or segment marker)")
                owner[n] = key
        seen: dict[str, str] = {}
        for role, n in landmarks.items():
            if n in seen:
                self.fail(f"landmarks.{role}", f"label {n!r} is also landmarks.{seen[n]}: two landmarks are two "
                                               "places (the same marker would make the joint centre or axis "
                                               "degenerate)")
            seen[n] = role

    def cluster_options(self, model: ModelOptions, trunk: TrunkReference, segments: dict[str, Segment],
                        landmarks: dict[str, str]) -> None:
        """Options of a cluster model that its markers cannot support fail here, at load, not at calibrate."""
        acromion = trunk.arm_side_acromion
        if model.moving_shoulder:
            key = "trunk.acromion" if trunk.kind == TrunkKind.isb_thorax else "trunk.right_acromion"
            if not acromion:
                self.fail("model.moving_shoulder", f"true needs {key}: the arm-side acromion marker (or a cluster "
                                                   "of at least 3) that the shoulder centre follows; set "
                                                   "moving_shoulder: false for a shoulder fixed in the trunk frame")
            if len(acromion) == 2:
                self.fail("model.moving_shoulder", f"{key} has 2 markers {list(acromion)}: the shoulder follows "
                                                   "one acromion marker (its displacement) or a cluster of at least "
                                                   "3 (its rigid fit); name one or add a third")
        if model.functional_joints:
            few = [s for s in SUPPORTS if len(segments[s].markers) < 3]
            if few:
                self.fail("model.functional_joints", f"needs at least 3 markers on each segment (the functional "
                                                     f"centres come from each cluster's rigid fit); segments.{few[0]}"
                                                     f".markers has {len(segments[few[0]].markers)}")

    def model_kind(self, value: Any) -> ModelKind:
        doc = self.mapping(value, "model", None, ("kind",))
        if doc["kind"] not in ModelKind.__members__:
            self.fail("model.kind", f"must be one of {', '.join(ModelKind)}, got {doc['kind']!r}")
        return ModelKind(doc["kind"])

    def model(self, value: Any, kind: ModelKind) -> ModelOptions:
        if kind == ModelKind.rigid_support:
            doc = self.mapping(value, "model", ("kind", "nominal"))
            nominal = NOMINAL_PARAMS.copy()
            if doc.get("nominal") is not None:
                given = self.mapping(doc["nominal"], "model.nominal", PARAM_NAMES, PARAM_NAMES)
                nominal = np.array([self.number(given[p], f"model.nominal.{p}") for p in PARAM_NAMES])
            return ModelOptions(kind=kind, nominal_params=nominal)
        doc = self.mapping(value, "model", ("kind", "shoulder_inset_mm", "acromion_inset_mm", "elbow_inset_mm",
                                            "moving_shoulder", "functional_joints"))
        insets = {}
        for key, default in (("shoulder_inset_mm", 25.0), ("acromion_inset_mm", 50.0), ("elbow_inset_mm", 35.0)):
            insets[key] = self.number(doc.get(key, default), f"model.{key}")
            if insets[key] < 0:
                self.fail(f"model.{key}", f"must be >= 0 (mm), got {insets[key]}")
        moving = doc.get("moving_shoulder", False)
        if not isinstance(moving, bool):
            self.fail("model.moving_shoulder", f"must be true or false, got {moving!r}")
        functional = doc.get("functional_joints", False)
        if not isinstance(functional, bool):
            self.fail("model.functional_joints", f"must be true or false, got {functional!r}")
        return ModelOptions(kind=kind, moving_shoulder=moving, functional_joints=functional,
                            shoulder_inset_mm=insets["shoulder_inset_mm"],
                            acromion_inset_mm=insets["acromion_inset_mm"], elbow_inset_mm=insets["elbow_inset_mm"])

    def trunk(self, value: Any) -> TrunkReference:
        doc = self.mapping(value, "trunk", None, ("kind",))
        kind = doc["kind"]
        if kind == TrunkKind.plate:
            doc = self.mapping(doc, "trunk", ("kind", "markers", "layout_mm"), ("markers", "layout_mm"))
            markers = self.labels(doc["markers"], "trunk.markers", 3)
            layout = self.layout(doc["layout_mm"], "trunk.layout_mm", len(markers))
            return TrunkReference(TrunkKind.plate, markers, layout)
        if kind == TrunkKind.sternum_acromions:
            keys = ("sternum", "left_acromion", "right_acromion")
            doc = self.mapping(doc, "trunk", ("kind", *keys), keys)
            sternum = self.label(doc["sternum"], "trunk.sternum")
            left = self.labels(doc["left_acromion"], "trunk.left_acromion")
            right = self.labels(doc["right_acromion"], "trunk.right_acromion")
            return TrunkReference(TrunkKind.sternum_acromions, (sternum, *left, *right), sternum=sternum,
                                  left_acromion=left, right_acromion=right)
        if kind == TrunkKind.isb_thorax:
            doc = self.mapping(doc, "trunk", ("kind", *ISB_THORAX_KEYS, "acromion"), ISB_THORAX_KEYS)
            thorax = tuple(self.label(doc[k], f"trunk.{k}") for k in ISB_THORAX_KEYS)
            value = doc.get("acromion")
            # One marker (a label) or a cluster (a list); absent: no acromion, a shoulder fixed in the thorax.
            if value is None:
                acromion: tuple[str, ...] = ()
            elif isinstance(value, str):
                acromion = (self.label(value, "trunk.acromion"),)
            else:
                acromion = self.labels(value, "trunk.acromion")
            return TrunkReference(TrunkKind.isb_thorax, (*thorax, *acromion), sternum=thorax[0], thorax=thorax,
                                  acromion=acromion)
        self.fail("trunk.kind", f"must be one of {', '.join(TrunkKind)}, got {kind!r}")

    def segments(self, value: Any, kind: ModelKind) -> dict[str, Segment]:
        doc = self.mapping(value, "segments", SUPPORTS, SUPPORTS)
        out = {}
        for s in SUPPORTS:
            key = f"segments.{s}"
            if kind == ModelKind.rigid_support:
                seg = self.mapping(doc[s], key, ("markers", "layout_mm"), ("markers", "layout_mm"))
                markers = self.labels(seg["markers"], f"{key}.markers", 3)
                out[s] = Segment(markers, self.layout(seg["layout_mm"], f"{key}.layout_mm", len(markers)))
            else:
                seg = self.mapping(doc[s], key, ("markers",), ("markers",))
                out[s] = Segment(self.labels(seg["markers"], f"{key}.markers", 1))
        return out

    def landmarks(self, value: Any, kind: ModelKind) -> dict[str, str]:
        if kind == ModelKind.rigid_support:
            if value:
                self.fail("landmarks", "a rigid_support model uses no landmarks (the support layouts are known)")
            return {}
        required = ("lateral_epicondyle", "radial_styloid", "ulnar_styloid")
        doc = self.mapping(value, "landmarks", LANDMARK_ROLES, required)
        shoulder = [r for r in ("greater_tubercle", "acromion") if r in doc]
        if len(shoulder) != 1:
            self.fail("landmarks", "give the shoulder's landmark: greater_tubercle or, where none is marked, "
                                   f"acromion (one of the two; got {shoulder or 'neither'})")
        return {role: self.label(doc[role], f"landmarks.{role}") for role in LANDMARK_ROLES if role in doc}

    def files(self, value: Any) -> FilePatterns:
        doc = self.mapping(value, "files", ("trial", "static", "keep", "ignore"), ("trial",))
        trial = self.regex(doc["trial"], "files.trial", ("subject", "task", "rep"))
        static = self.regex(doc["static"], "files.static", ("subject",)) if doc.get("static") is not None else None
        keep = self.mapping(doc.get("keep") or {}, "files.keep")
        for group, wanted in keep.items():
            if group not in trial.groupindex or group in ("subject", "task", "rep"):
                self.fail(f"files.keep.{group}", "must name another named group of files.trial "
                                                 f"(its groups: {sorted(trial.groupindex)})")
            if not isinstance(wanted, str):
                self.fail(f"files.keep.{group}", f"must be the group's text (a string), got {wanted!r}")
        ignore = doc.get("ignore") or []
        if not isinstance(ignore, list):
            self.fail("files.ignore", f"must be a list of regular expressions, got {ignore!r}")
        return FilePatterns(trial, static, dict(keep), tuple(self.regex(p, f"files.ignore[{i}]", ())
                                                             for i, p in enumerate(ignore)))

    def tasks(self, value: Any) -> dict[str, TaskMapping]:
        doc = self.mapping(value, "tasks")
        if not doc:
            self.fail("tasks", "must map at least one recorded task label to a task")
        out = {}
        for label, entry in doc.items():
            key = f"tasks.{label}"
            if not isinstance(label, str):
                self.fail(key, f"the recorded task label must be text: quote it ('{label}'); YAML read {label!r} as a "
                               f"{type(label).__name__}")
            out[label] = self.lab_task(entry, key) if isinstance(entry, dict) and "task" not in entry \
                else self.paper_task(entry, key)
        twice = sorted(t for t, c in Counter(m.task for m in out.values()).items() if c > 1)
        if twice:
            self.fail("tasks", f"task id(s) {twice} mapped from more than one recorded label")
        return out

    def paper_task(self, entry: Any, key: str) -> TaskMapping:
        """``id`` or ``{task: id, label: text}``: a task of Table 5, with its class."""
        if isinstance(entry, dict):
            entry = self.mapping(entry, key, ("task", "label"), ("task",))
            task, text = entry["task"], entry.get("label")
        else:
            task, text = entry, None
        if isinstance(task, bool) or not isinstance(task, int) or task not in TASKS:
            self.fail(key, f"the paper task must be an id 1-{max(TASKS)} (Table 5), got {task!r} (a lab's own task "
                           "is {id: n, name: text, class: c} with n outside 1-30)")
        if text is not None and not isinstance(text, str):
            self.fail(f"{key}.label", f"must be text, got {text!r}")
        return TaskMapping(task, text if text else TASKS[task][1], TASKS[task][0])

    def lab_task(self, entry: dict[Any, Any], key: str) -> TaskMapping:
        """``{id: n, name: text, class: c}``: a lab's own task (an id outside Table 5, a class or none)."""
        entry = self.mapping(entry, key, ("id", "name", "class"), ("id", "name"))
        task, name, cls = entry["id"], entry["name"], entry.get("class")
        low, high = TASK_ID_RANGE
        if isinstance(task, bool) or not isinstance(task, int) or not low <= task <= high:
            self.fail(f"{key}.id", f"must be an integer {low}-{high} (the trial key's task id), got {task!r}")
        if task in TASKS:
            self.fail(f"{key}.id", f"{task} is the paper's task {task} ({TASKS[task][1]}): write {{task: {task}}} to "
                                   f"mean that task, or give the lab's own task an id {max(TASKS) + 1}-{high}")
        if not isinstance(name, str) or not name.strip():
            self.fail(f"{key}.name", f"must be the task's name (text), got {name!r}")
        if cls is not None and (not isinstance(cls, str) or not CLASS_NAME.fullmatch(cls)):
            self.fail(f"{key}.class", f"must be a class name (letters, digits, '_', '-') or null for none, got {cls!r}")
        return TaskMapping(task, name.strip(), None if cls in (None, "none") else cls)
