"""The evaluation protocol: every method on every held-out human segment, learned only from other subjects.

**Targets.** Each identified trial gives one human segment
(:func:`cut_segments`: its first point-to-point movement, or the whole
trial): sample times ``t`` (m,) s from 0, joint angles ``q_h`` (m, 7) rad,
start pose ``q_h[0]``, goal pose ``q_h[-1]``, duration ``T = t[-1]``.

**Folds.** Subjects are split into folds (:func:`~pipeline.stages.evaluate.folds.subject_folds`:
leave one subject out, or k folds of whole subjects). For a fold, everything
a learned method uses comes from the segments of the *training* subjects; the
held-out subjects' segments are only scored.

**Training groups.** A learned method learns either from the training
segments of the held-out trial's task (``per_task``; if the task has fewer
than ``min_group_trials`` of them, its task class, and if that has too few,
all tasks) or from all training segments (``global``, the paper's single
basis). Tasks and classes are the dataset's (its task table: a lab's own tasks
and classes included); a task of no class is grouped alone, going from its
own segments straight to all tasks. One model per fold and group, built when
first needed.

**The per-fold fPCA.** The group's segments are brought onto normalised time
``u = t / T`` in [0, 1] and resampled on ``n_samples`` points
(:func:`~pipeline.stages.evaluate.methods.resample_segment`): an affine time
map per segment, eq. 4 with stretch and shift fixed by the segment's own
onset and stop instead of fitted to a reference trial. So no reference
(which could be a held-out subject's trial) enters; the fpca stage's basis,
fitted on the normalize stage's reference-aligned whole trials, is *not*
used. Then eq. 5-8 per joint (:func:`pipeline.core.motion.functional_pca.fit_all_joints`
with the fpca stage's representation and smoothing), ``s = min(n_components,
n - 1)`` components for a group of ``n`` segments.

**Methods** (:mod:`pipeline.stages.evaluate.methods`):

* ``fpca_closed_form``: the paper's M = 1 free motion (eq. 13-16, with the
  ``S_0(0)`` term of eq. 13) on the fold's basis, over the plan stage's
  basis window and time map. It is computed as the prior's conditional mean
  with one component: with ``s = 1`` the two endpoint conditions determine
  ``(qbar_j, alpha_j1)`` uniquely, so the prior drops out and the result is
  the closed form exactly (tested against the plan stage's ``closed_form``);
* ``fpca_map``: the most probable motion under the Ledoit-Wolf Gaussian prior
  of the group's ``(qbar, alpha_1..alpha_s)`` of all joints, conditioned on
  both poses;
* ``fpca_map_personal``: ``fpca_map`` with the prior made the held-out person's own by a
  hierarchical Gaussian over the training people (:class:`~pipeline.stages.evaluate.methods.PersonalFpca`),
  updated with the first ``k`` (by rep number) of their *other* repetitions of the task, one row
  per ``k`` of ``evaluate.personal_k`` (its ``personal_k``); a trial with fewer than ``k`` other
  repetitions gets no row for that ``k``, only a stated reason (:attr:`FoldOutcome.skipped`);
* ``min_jerk``, ``linear``: per-joint interpolation, nothing learned;
* ``promp``: a ProMP learned from the group's segments, conditioned on both poses;
* ``dmp``: a DMP imitated from the group's mean segment, run from the start to the goal over the
  segment's duration.

**Human floors** (references, not planners: ``reference`` is true in their rows, and they never
count as ``closest``), each a human segment time-normalised onto the scored one and
endpoint-corrected by a linear blend (:class:`~pipeline.stages.evaluate.methods.BlendedTemplate`):

* ``human_repeat``: each of the held-out person's *other* repetitions of the same task; the row
  holds the median of each figure over them (the motion kept is the repetition with the median
  joint RMSE). A trial whose person has no other repetition of the task gets no row, only a
  stated reason (:attr:`FoldOutcome.skipped`);
* ``human_others``: the mean of the training people's segments of the task (its ``per_task``
  group with at least one segment).

**Metrics** (:mod:`pipeline.stages.evaluate.metrics`) of each motion
against its human segment, every method sampled at the segment's own sample
times; a ``human`` row per trial holds the segment's own smoothness
figures. ``closest`` marks, per trial, the method (and grouping) with the
lowest joint RMSE among the planners.

**Adding a method.** A method is a name and kind in
:data:`pipeline.config.evaluate.METHOD_KINDS` and a producer in :data:`PRODUCERS`: a function of
the fold (:class:`FoldData`: its training groups and models, and the held-out person's own other
segments through :meth:`FoldData.own_repetitions`), the scored segment and the grouping, which
returns the motion(s) to score (:class:`Produced`).
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.config.evaluate import HUMAN, LEARNED, METHOD_KINDS, REFERENCES, EvaluateConfig, MethodKind
from pipeline.config.fpca import FpcaConfig
from pipeline.config.plan import BasisWindow, TimeWarp
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.motion.functional_pca import basis_and_scores, fit_all_joints
from pipeline.core.motion.humanlike import (
    finite_difference_derivatives,
    jerk_figures_batch,
    sparc_batch,
    speed_peak_counts,
)
from pipeline.core.motion.records import FunctionalBasis
from pipeline.core.motion.trajectory import BasisInterpolant, resolve_window
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.tasks import PAPER_TASKS, TaskTable
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.evaluate.folds import Fold, subject_folds
from pipeline.stages.evaluate.methods import (
    BlendedTemplate,
    DMPMethod,
    FpcaMap,
    Linear,
    MinimumJerk,
    MotionMethod,
    PersonalFpca,
    ProMPMethod,
    ScorePrior,
    fit_person_covariances,
    fit_score_prior,
    promp_weights,
    resample_segment,
    score_vectors,
)
from pipeline.stages.evaluate.metrics import hand_path, score_motions
from pipeline.stages.evaluate.segments import Segment, find_segment, joint_speed_norm


@dataclass(frozen=True)
class HumanSegment:
    """One held-out (or training) human movement.

    Attributes
    ----------
    key : TrialKey
    segment : Segment
        Its frames in the trial (``first``, ``last``) and how its end was found.
    first_frame, last_frame : int
        The identify stage's frame numbers of ``segment.first`` and ``segment.last``.
    time_s : array, shape (m,)
        Sample times from the segment's start (s), ``time_s[0] = 0``.
    q_rad : array, shape (m, 7)
        Joint angles (rad).
    """

    key: TrialKey
    segment: Segment
    first_frame: int
    last_frame: int
    time_s: FloatArray
    q_rad: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])


@dataclass(frozen=True)
class TrialJoints:
    """One identified trial: frame numbers (n,), times (n,) s, angles (n, 7) rad, ``ok`` (n,) bool."""

    key: TrialKey
    frame: np.ndarray
    time_s: FloatArray
    q_rad: FloatArray
    ok: np.ndarray


def cut_segments(trials: Iterable[TrialJoints],
                 settings: EvaluateConfig) -> tuple[list[HumanSegment], list[tuple[TrialKey, str, str]]]:
    """The human segment of every trial, and the trials that have none: ``(key, reason, detail)``.

    Reasons: ``no_segment`` (no onset, no stop, or shorter than
    ``evaluate.segments.min_duration_s``: the detail says which) and
    ``gap_in_segment`` (a frame of the segment had no usable marker, so its
    angles are the filter's prediction, not a measurement).
    """
    seg_cfg = settings.segments
    found: list[HumanSegment] = []
    rejected: list[tuple[TrialKey, str, str]] = []
    for trial in trials:
        try:
            seg = find_segment(trial.time_s, trial.q_rad, mode=str(settings.segment), onset_frac=seg_cfg.onset_frac,
                               stop_frac=seg_cfg.stop_frac, min_hold_s=seg_cfg.min_hold_s,
                               dip_prominence=seg_cfg.dip_prominence, min_duration_s=seg_cfg.min_duration_s,
                               peak_frac=seg_cfg.peak_frac, lowpass_hz=seg_cfg.lowpass_hz or None)
        except ValueError as exc:
            rejected.append((trial.key, "no_segment", str(exc)))
            continue
        bad = np.flatnonzero(~np.asarray(trial.ok[seg.frames], dtype=bool))
        if bad.size:
            rejected.append((trial.key, "gap_in_segment",
                             f"{bad.size} frame(s) of frames {trial.frame[seg.first]}-{trial.frame[seg.last]} "
                             f"without a usable marker, first {trial.frame[seg.first + bad[0]]}"))
            continue
        t = np.asarray(trial.time_s[seg.frames], dtype=float)
        found.append(HumanSegment(trial.key, seg, int(trial.frame[seg.first]), int(trial.frame[seg.last]),
                                  t - t[0], np.asarray(trial.q_rad[seg.frames], dtype=float)))
    return found, rejected


# --------------------------------------------------------------------------- training groups


@dataclass(frozen=True)
class Group:
    """Which training segments a learned model uses: ``kind`` task | class | all, and its ``value``."""

    kind: str
    value: int | str | None = None

    @property
    def label(self) -> str:
        """How rows and messages name the group: ``task 5``, ``class transitive``, ``all tasks``."""
        return {"task": f"task {self.value}", "class": f"class {self.value}"}.get(self.kind, "all tasks")

    def holds(self, key: TrialKey, tasks: TaskTable = PAPER_TASKS) -> bool:
        """Whether the trial ``key`` belongs to the group (``tasks``: the dataset's task table)."""
        if self.kind == "task":
            return key.task == self.value
        if self.kind == "class":
            return tasks.class_of(key.task) == self.value
        return True


def training_group(task: int, grouping: str, train_keys: Sequence[TrialKey] | Counter, min_trials: int,
                   tasks: TaskTable = PAPER_TASKS) -> Group:
    """The group a learned method of ``grouping`` (per_task | global) uses for a held-out trial of ``task``.

    ``train_keys``: the training trials' keys, or their count per task (a :class:`collections.Counter`).
    """
    per_task = train_keys if isinstance(train_keys, Counter) else Counter(k.task for k in train_keys)
    if grouping == "per_task":
        if per_task[task] >= min_trials:
            return Group("task", int(task))
        cls = tasks.class_of(task)
        if cls is not None and sum(n for t, n in per_task.items() if tasks.class_of(t) == cls) >= min_trials:
            return Group("class", cls)
    return Group("all")


@dataclass(frozen=True)
class ModelSettings:
    """What the learned models of a fold depend on (from ``evaluate.*``, ``fpca.*`` and ``plan.*``)."""

    methods: tuple[str, ...]
    n_components: int
    n_samples: int
    fpca: FpcaConfig
    basis_window: BasisWindow | tuple[float, float]
    time_warp: TimeWarp
    promp_n_weights: int
    promp_n_steps: int
    promp_noise_std_rad: float
    promp_weight_ridge: float
    promp_covariance: str
    seed: int
    shrinkage: float | None = None
    dmp_n_weights: int = 10
    dmp_alpha_y: float = 25.0
    dmp_smooth_scaling: bool = False
    dmp_regularization: float = 0.0
    personal_k: tuple[int, ...] = (1, 2, 4)
    personal_shrinkage: float | None = None
    personal_between_scale: float = 1.0

    @classmethod
    def from_config(cls, evaluate: EvaluateConfig, fpca: FpcaConfig, basis_window: BasisWindow | tuple[float, float],
                    time_warp: TimeWarp, seed: int) -> ModelSettings:
        """The settings of ``evaluate.*`` and ``fpca.*``, the plan stage's basis window and time map, and the seed."""
        p, d = evaluate.promp, evaluate.dmp
        return cls(tuple(evaluate.methods), evaluate.n_components, evaluate.n_samples, fpca, basis_window, time_warp,
                   p.n_weights_per_dim, p.n_steps, p.noise_std_rad, p.weight_ridge, str(p.covariance), int(seed),
                   evaluate.shrinkage, d.n_weights_per_dim, float(d.alpha_y), bool(d.smooth_scaling),
                   float(d.regularization), tuple(int(k) for k in evaluate.personal_k),
                   evaluate.personal_shrinkage, float(evaluate.personal_between_scale))


@dataclass
class GroupModel:
    """The learned methods of one fold and group; ``failures`` names those that could not be built and why."""

    group: Group
    n_train: int
    methods: dict[str, MotionMethod] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)  # what a built method's rows should say (a regularised prior)
    personal: PersonalFpca | None = None  # fpca_map_personal's model (a map per person, made from their repetitions)


@dataclass(frozen=True)
class SegmentFeatures:
    """What the learned methods take from each segment, computed once for every fold.

    Attributes
    ----------
    curves : array, shape (n_segments, n_samples, 7)
        The segments on normalised time (rad), the fPCA's input.
    promp_weights : array, shape (n_segments, 7 n_weights_per_dim), or None
        Their ProMP weights (None when ``promp`` is not evaluated).
    """

    curves: FloatArray
    promp_weights: FloatArray | None


def segment_features(segments: Sequence[HumanSegment], settings: ModelSettings) -> SegmentFeatures:
    """The :class:`SegmentFeatures` of ``segments``."""
    curves = np.stack([resample_segment(s.time_s, s.q_rad, settings.n_samples) for s in segments])
    weights = None
    if "promp" in settings.methods:
        weights = promp_weights([(s.time_s, s.q_rad) for s in segments], n_weights_per_dim=settings.promp_n_weights,
                                n_steps=settings.promp_n_steps)
    return SegmentFeatures(curves, weights)


def fit_segment_basis(curves: FloatArray, settings: ModelSettings) -> tuple[FunctionalBasis, FloatArray, FloatArray]:
    """Eq. 5-8 on segments on normalised time.

    Parameters
    ----------
    curves : array, shape (n, n_samples, 7)
        The group's segments on normalised time (rad).

    Returns
    -------
    basis : FunctionalBasis
    q_bar : array, shape (n, 7)
        Time-averaged postures (rad).
    alpha : array, shape (n, 7, s)
        Component weights, ``s = min(n_components, n - 1)``.
    """
    t_norm = np.linspace(0.0, 1.0, settings.n_samples)
    s = min(settings.n_components, curves.shape[0] - 1)
    # scikit-learn's PCA may choose its randomized solver on large groups, which draws from numpy's
    # global random state (no random_state is passed down): seeding it keeps the basis reproducible.
    np.random.seed(settings.seed)  # noqa: NPY002 - the global state is the one scikit-learn reads
    return basis_and_scores(t_norm, fit_all_joints(t_norm, curves, replace(settings.fpca, n_components=s)))


def build_group_model(group: Group, members: np.ndarray, features: SegmentFeatures,
                      settings: ModelSettings, subjects: np.ndarray | None = None) -> GroupModel:
    """The group's learned methods (those of ``settings.methods``), each built or its failure recorded.

    ``members`` (n,) int: the indices of the group's training segments into ``features``;
    ``subjects`` (n,) int: their people (needed by ``fpca_map_personal`` only).
    """
    model = GroupModel(group, int(members.size))
    wanted = [m for m in settings.methods if m in LEARNED]
    fpc = [m for m in wanted if m.startswith("fpca")]
    if fpc:
        try:
            if members.size < 2:
                raise ValueError(f"{members.size} training segment(s); an fPCA basis needs at least 2")
            basis, q_bar, alpha = fit_segment_basis(features.curves[members], settings)
            window = resolve_window(settings.basis_window, basis, settings.time_warp)
            values = BasisInterpolant.from_basis(basis, window, warp=settings.time_warp).evaluate
        except (ValueError, np.linalg.LinAlgError) as exc:
            model.failures.update(dict.fromkeys(fpc, f"{group.label}: {exc}"))
        else:
            priors: dict[int | None, ScorePrior] = {}  # fpca_map and fpca_map_personal share the full prior
            for name in fpc:
                try:
                    n_used = 1 if name == "fpca_closed_form" else None  # the closed form: one component
                    if n_used not in priors:
                        priors[n_used] = fit_score_prior(q_bar, alpha, n_used, shrinkage=settings.shrinkage)
                    prior = priors[n_used]
                    if name == "fpca_map_personal":
                        if subjects is None:
                            raise ValueError("the training segments' people were not given")
                        covariances = fit_person_covariances(score_vectors(q_bar, alpha), subjects,
                                                             settings.personal_shrinkage,
                                                             between_scale=settings.personal_between_scale)
                        model.personal = PersonalFpca(covariances, basis, FpcaMap(prior=prior, basis_values=values))
                        continue
                    model.methods[name] = FpcaMap(prior=prior, basis_values=values)
                    if prior.regularised and name == "fpca_map":  # the closed form does not depend on its prior
                        model.notes[name] = (f"{group.label}: the shrunk score covariance was singular; "
                                             f"{prior.ridge:.3g} added to its diagonal")
                except (ValueError, np.linalg.LinAlgError) as exc:
                    model.failures[name] = f"{group.label}: {exc}"
    if "promp" in wanted:
        assert features.promp_weights is not None  # segment_features computes them when promp is evaluated
        try:
            model.methods["promp"] = ProMPMethod(
                features.promp_weights[members], n_weights_per_dim=settings.promp_n_weights,
                noise_std_rad=settings.promp_noise_std_rad, weight_ridge=settings.promp_weight_ridge,
                covariance=settings.promp_covariance)
        except (ValueError, np.linalg.LinAlgError) as exc:
            model.failures["promp"] = f"{group.label}: {exc}"
    if "dmp" in wanted:
        try:
            model.methods["dmp"] = DMPMethod.from_curves(
                features.curves[members], n_weights_per_dim=settings.dmp_n_weights, alpha_y=settings.dmp_alpha_y,
                smooth_scaling=settings.dmp_smooth_scaling, regularization=settings.dmp_regularization)
        except (ValueError, np.linalg.LinAlgError) as exc:
            model.failures["dmp"] = f"{group.label}: {exc}"
    return model


# --------------------------------------------------------------------------- scoring


def smoothness(time_s: FloatArray, q: FloatArray) -> list[dict[str, float]]:
    """Jerk norm, log dimensionless jerk, SPARC and speed-norm peaks of ``k`` sampled motions
    ``q`` (k, n, 7) rad at ``time_s`` (n,) s, one mapping each (core/motion/humanlike.py)."""
    v, j = finite_difference_derivatives(time_s, q)
    speed = np.linalg.norm(v, axis=-1)  # (k, n)
    jerk_norm, _, _, ldlj = jerk_figures_batch(time_s, speed, j)
    fs_hz = (time_s.size - 1) / float(time_s[-1] - time_s[0])
    arc = sparc_batch(speed, fs_hz)
    peaks = speed_peak_counts(speed.T)
    return [{"jerk_norm_rad": float(jerk_norm[i]), "log_dimensionless_jerk": float(ldlj[i]), "sparc": float(arc[i]),
             "speed_peaks": int(peaks[i])} for i in range(speed.shape[0])]


_NAN_METRICS = {"joint_rmse_deg": np.nan, **{f"joint_rmse_{q}_deg": np.nan for q in JOINT_COLUMNS},
                "hand_rmse_mm": np.nan, "speed_correlation": np.nan, "start_error_rad": np.nan,
                "goal_error_rad": np.nan, "jerk_norm_rad": np.nan, "log_dimensionless_jerk": np.nan, "sparc": np.nan,
                "speed_peaks": None}


def _row(seg: HumanSegment, fold: int, method: str, basis: str, group: str, n_train: int, status: str, message: str,
         metrics: dict, personal_k: int | None = None) -> dict:
    return {"method": method, "basis": basis, "subject": seg.key.subject, "task": seg.key.task, "rep": seg.key.rep,
            "task_class": None, "fold": fold, "segment_start_frame": seg.first_frame,
            "segment_end_frame": seg.last_frame, "segment_end_rule": seg.segment.end_rule, "duration_s": seg.duration_s,
            "n_samples": int(seg.time_s.size), "training_group": group, "n_training": n_train, "status": status,
            "message": message, **metrics, "reference": method in REFERENCES, "closest": False,
            "personal_k": personal_k}


def _scored(time_s: FloatArray, motions: FloatArray, q_h: FloatArray, geometry: ArmGeometry | None, human_hand,
            human_speed) -> list[dict]:
    """The row figures of ``motions`` (k, n, 7) rad against the human segment ``q_h`` (n, 7), one dict each."""
    scored = score_motions(time_s, motions, q_h, hand=hand_path(geometry) if geometry is not None else None,
                           human_hand_mm=human_hand, human_speed=human_speed, smoothness=smoothness)
    return [{"joint_rmse_deg": m.joint_rmse_deg,
             **{f"joint_rmse_{name}_deg": v for name, v in zip(JOINT_COLUMNS, m.joint_rmse_per_joint_deg,
                                                                 strict=True)},
             "hand_rmse_mm": m.hand_rmse_mm, "speed_correlation": m.speed_correlation,
             "start_error_rad": m.start_error_rad, "goal_error_rad": m.goal_error_rad, **m.smoothness}
            for m in scored]


@dataclass
class FoldOutcome:
    """Rows of ``results.parquet``, the sampled motions ``(method, basis, key, time_s, q)`` of one fold, and
    ``skipped``: ``(key, method, reason)`` of the trials a method has no row for (a floor with nothing to compare)."""

    rows: list[dict]
    motions: list[tuple[str, str, tuple[int, int, int], FloatArray, FloatArray]]
    skipped: list[tuple[TrialKey, str, str]] = field(default_factory=list)


@dataclass
class FoldData:
    """What a fold's producers read: its segments, training side, groups and (lazily built) group models.

    ``train_index`` (n_train,) int: the training segments' indices into ``segments``; ``test_index``
    likewise for the held-out subjects' segments.
    """

    index: int
    segments: Sequence[HumanSegment]
    features: SegmentFeatures
    train_index: np.ndarray
    test_index: np.ndarray
    settings: ModelSettings
    min_group_trials: int
    tasks: TaskTable = PAPER_TASKS
    models: dict[Group, GroupModel] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.train_keys = [self.segments[i].key for i in self.train_index]
        self.task_counts = Counter(k.task for k in self.train_keys)
        self.train_subjects = np.array([k.subject for k in self.train_keys], dtype=int)
        self._own: dict[tuple[int, int], list[int]] = {}
        self._members: dict[Group, np.ndarray] = {}
        self._templates: dict[Group, BlendedTemplate] = {}
        for i in self.test_index:
            key = self.segments[i].key
            self._own.setdefault((key.subject, key.task), []).append(int(i))

    def group(self, task: int, grouping: str, min_trials: int | None = None) -> Group:
        """The training group of a held-out trial of ``task`` (:func:`training_group` on this fold's training side)."""
        return training_group(task, grouping, self.task_counts, self.min_group_trials if min_trials is None
                              else min_trials, self.tasks)

    def _inside(self, group: Group) -> np.ndarray:
        """Which training segments (n_train,) bool belong to ``group`` (found once per group)."""
        if group not in self._members:
            self._members[group] = np.array([group.holds(k, self.tasks) for k in self.train_keys], dtype=bool)
        return self._members[group]

    def members(self, group: Group) -> np.ndarray:
        """Indices into ``segments`` of the group's training segments."""
        return self.train_index[self._inside(group)]

    def model(self, group: Group) -> GroupModel:
        """The group's learned methods, built when first asked for."""
        if group not in self.models:
            inside = self._inside(group)
            self.models[group] = build_group_model(group, self.train_index[inside], self.features, self.settings,
                                                   self.train_subjects[inside])
        return self.models[group]

    def mean_template(self, group: Group) -> BlendedTemplate:
        """The mean of the group's training segments on normalised time, as a template (made once per group)."""
        if group not in self._templates:
            mean = self.features.curves[self.members(group)].mean(axis=0)
            self._templates[group] = BlendedTemplate(np.linspace(0.0, 1.0, mean.shape[0]), mean)
        return self._templates[group]

    def own_repetition_indices(self, seg: HumanSegment) -> list[int]:
        """Indices into ``segments`` of the held-out person's other segments of ``seg``'s task, in repetition order."""
        return [i for i in self._own.get((seg.key.subject, seg.key.task), []) if self.segments[i].key != seg.key]

    def own_repetitions(self, seg: HumanSegment) -> list[HumanSegment]:
        """The held-out person's other segments of ``seg``'s task (never ``seg`` itself), in repetition order."""
        return [self.segments[i] for i in self.own_repetition_indices(seg)]


@dataclass(frozen=True)
class Produced:
    """What a producer returns for one scored segment and grouping.

    Attributes
    ----------
    motions : tuple of arrays, shape (m, 7)
        The motion(s) at the segment's sample times (rad). Several (a floor over repetitions): the row
        holds the median of each figure over them.
    group : str
        What it learnt from (``task 12``, ``subject 3, task 12``), for the row's ``training_group``.
    n_train : int
        Segments it learnt from (``n_training``).
    note : str
        The row's message.
    failure : str, optional
        The method could not produce a motion: a ``failed`` row with this message.
    skip : str, optional
        The method does not apply to this trial: no row, this reason in :attr:`FoldOutcome.skipped`.
    personal_k : int, optional
        ``fpca_map_personal``'s number of own repetitions (the row's ``personal_k``).

    A producer returns one :class:`Produced`, or a tuple of them for a method with variants (one
    row each: ``fpca_map_personal``'s values of ``personal_k``).
    """

    motions: tuple[FloatArray, ...] = ()
    group: str = ""
    n_train: int = 0
    note: str = ""
    failure: str | None = None
    skip: str | None = None
    personal_k: int | None = None


def _generated(generator: MotionMethod, seg: HumanSegment, group: str = "", n_train: int = 0,
               note: str = "") -> Produced:
    try:
        q = generator.generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s, seg.time_s)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return Produced(group=group, n_train=n_train, failure=str(exc))
    return Produced((q,), group, n_train, note)


_BASELINES: dict[str, MotionMethod] = {"min_jerk": MinimumJerk(), "linear": Linear()}


def _baseline(data: FoldData, seg: HumanSegment, grouping: str, method: str) -> Produced:
    return _generated(_BASELINES[method], seg)


def _learned(data: FoldData, seg: HumanSegment, grouping: str, method: str) -> Produced:
    group = data.group(seg.key.task, grouping)
    model = data.model(group)
    generator = model.methods.get(method)
    if generator is None:
        return Produced(group=group.label, n_train=model.n_train, failure=model.failures.get(method, "not built"))
    return _generated(generator, seg, group.label, model.n_train, model.notes.get(method, ""))


def _personal(data: FoldData, seg: HumanSegment, grouping: str, method: str) -> tuple[Produced, ...]:
    """``fpca_map_personal`` for each ``k`` of ``settings.personal_k``, from the first ``k`` of the person's
    other repetitions by rep number (:class:`~pipeline.stages.evaluate.methods.PersonalFpca`)."""
    group = data.group(seg.key.task, grouping)
    model = data.model(group)
    own = data.own_repetition_indices(seg)
    made = []
    for k in data.settings.personal_k:
        if len(own) < k:
            made.append(Produced(skip=f"subject {seg.key.subject} has {len(own)} other repetition(s) of task "
                                      f"{seg.key.task}, fewer than k={k}", personal_k=k))
            continue
        if model.personal is None:
            made.append(Produced(group=group.label, n_train=model.n_train, personal_k=k,
                                 failure=model.failures.get(method, "not built")))
            continue
        chosen = own[:k]
        try:
            generator = model.personal.for_person(data.features.curves[chosen])
        except (ValueError, np.linalg.LinAlgError) as exc:
            made.append(Produced(group=group.label, n_train=model.n_train, personal_k=k, failure=str(exc)))
            continue
        reps = [data.segments[i].key.rep for i in chosen]
        made.append(replace(_generated(generator, seg, group.label, model.n_train,
                                       f"own repetitions {reps} of subject {seg.key.subject}"), personal_k=k))
    return tuple(made)


def _human_repeat(data: FoldData, seg: HumanSegment, grouping: str, method: str) -> Produced:
    others = data.own_repetitions(seg)
    label = f"subject {seg.key.subject}, task {seg.key.task}"
    if not others:
        return Produced(skip=f"subject {seg.key.subject} has no other repetition of task {seg.key.task}")
    motions = tuple(BlendedTemplate(o.time_s, o.q_rad).generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s,
                                                                seg.time_s) for o in others)
    return Produced(motions, label, len(others), f"median over repetitions {[o.key.rep for o in others]}")


def _human_others(data: FoldData, seg: HumanSegment, grouping: str, method: str) -> Produced:
    group = data.group(seg.key.task, "per_task", min_trials=1)
    members = data.members(group)
    if members.size == 0:
        return Produced(group=group.label, failure=f"{group.label}: no training segment")
    return _generated(data.mean_template(group), seg, group.label, int(members.size))


#: Producer of each method: ``(fold, scored segment, grouping, method name) -> Produced``.
PRODUCERS = {"min_jerk": _baseline, "linear": _baseline, "fpca_closed_form": _learned, "fpca_map": _learned,
             "fpca_map_personal": _personal, "promp": _learned, "dmp": _learned, "human_repeat": _human_repeat,
             "human_others": _human_others}
if set(PRODUCERS) != set(METHOD_KINDS):  # one registry: every configured method has a producer
    raise ImportError(f"PRODUCERS {sorted(PRODUCERS)} and METHOD_KINDS {sorted(METHOD_KINDS)} differ")


def _median_metrics(scored: list[dict]) -> dict:
    """Per figure, the median over several motions' figures (``speed_peaks`` rounded to a count)."""
    if len(scored) == 1:
        return scored[0]
    names = list(scored[0])
    values = np.array([[np.nan if d[k] is None else float(d[k]) for k in names] for d in scored])  # (motions, figures)
    with warnings.catch_warnings():  # a figure NaN for every motion stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(values, axis=0)
    out: dict = {}
    for k, m in zip(names, med.tolist(), strict=True):
        out[k] = (None if not np.isfinite(m) else int(round(m))) if k == "speed_peaks" else m
    return out


def _variant(method: str, grouping: str, personal_k: int | None) -> str:
    """A method's name in skip lists: ``fpca_map_personal k=2 (per_task)``, ``human_repeat``."""
    if personal_k is None:
        return method
    return f"{method} k={personal_k}" + (f" ({grouping})" if grouping else "")


def _add(outcome: FoldOutcome, trial_rows: list[dict], made: Produced, scored: list[dict], seg: HumanSegment,
         fold_index: int, method: str, grouping: str, keep: bool, key: tuple[int, int, int], kept_k: int) -> None:
    """One :class:`Produced` into a row (or a skip), from its motions' figures ``scored``; keep its motion if asked.

    ``trajectories.parquet`` has one motion per method and grouping: of a method with variants,
    the variant with ``personal_k == kept_k`` (the first of ``evaluate.personal_k``).
    """
    if made.skip is not None:
        outcome.skipped.append((seg.key, _variant(method, grouping, made.personal_k), made.skip))
        return
    if made.failure is not None:
        trial_rows.append(_row(seg, fold_index, method, grouping, made.group, made.n_train, "failed", made.failure,
                               dict(_NAN_METRICS), made.personal_k))
        return
    trial_rows.append(_row(seg, fold_index, method, grouping, made.group, made.n_train, "ok", made.note,
                           _median_metrics(scored), made.personal_k))
    if keep and made.personal_k in (None, kept_k):
        rmse = np.array([m["joint_rmse_deg"] for m in scored])
        shown = int(np.argmin(np.abs(rmse - np.median(rmse))))
        outcome.motions.append((method, grouping, key, seg.time_s, made.motions[shown]))


def _scorable(made: Produced) -> bool:
    return made.skip is None and made.failure is None


def evaluate_fold(fold_index: int, fold: Fold, segments: Sequence[HumanSegment], features: SegmentFeatures,
                  geometries: dict[int, ArmGeometry], groupings: Sequence[str], settings: ModelSettings,
                  min_group_trials: int, keep_motions: frozenset[TrialKey] | None = None,
                  tasks: TaskTable = PAPER_TASKS) -> FoldOutcome:
    """Every method on every held-out segment of one fold (module docstring).

    Parameters
    ----------
    fold_index : int
    fold : Fold
        Indices into ``segments`` of the held-out subjects' segments and the training subjects'.
    segments : sequence of HumanSegment
    features : SegmentFeatures
        Of ``segments`` (:func:`segment_features`).
    geometries : dict subject -> ArmGeometry
        Calibrated arms, for the hand path (a subject without one gets ``hand_rmse_mm`` NaN).
    groupings : sequence of str
        ``per_task`` and/or ``global``.
    keep_motions : frozenset of TrialKey, optional
        Trials whose sampled motions are returned (None: all).
    tasks : TaskTable
        The dataset's tasks (:mod:`pipeline.core.artifacts.tasks`): the classes of the training
        groups and of the rows' ``task_class`` (null for a task of no class).
    """
    test_index = np.asarray(fold.test, dtype=int)
    train_index = np.asarray(fold.train, dtype=int)
    overlap = {segments[i].key.subject for i in test_index} & {segments[i].key.subject for i in train_index}
    if overlap:
        raise ValueError(f"fold {fold_index}: subjects {sorted(overlap)} are on both sides")
    data = FoldData(fold_index, segments, features, train_index, test_index, settings, min_group_trials, tasks)
    outcome = FoldOutcome([], [])
    for i in test_index:
        seg = segments[i]
        t, q_h = seg.time_s, seg.q_rad
        geometry = geometries.get(seg.key.subject)
        human_hand = hand_path(geometry)(q_h) if geometry is not None else None
        human_speed = joint_speed_norm(t, q_h)
        keep = keep_motions is None or seg.key in keep_motions
        key = (seg.key.subject, seg.key.task, seg.key.rep)
        made_here: list[tuple[str, str, Produced]] = []
        for method in settings.methods:
            for grouping in (groupings if METHOD_KINDS[method] == MethodKind.learned else ("",)):
                produced = PRODUCERS[method](data, seg, grouping, method)
                made_here.extend((method, grouping, made)
                                 for made in (produced if isinstance(produced, tuple) else (produced,)))
        # The human row and every method's motions of this trial share its sample times: scored in one batch.
        motions = [q_h, *(q for _, _, made in made_here if _scorable(made) for q in made.motions)]
        scored = _scored(t, np.stack(motions), q_h, geometry, human_hand, human_speed)
        trial_rows = [_row(seg, fold_index, HUMAN, "", "", 0, "ok", "", scored[0])]
        if keep:
            outcome.motions.append((HUMAN, "", key, t, q_h))
        cursor = 1
        for method, grouping, made in made_here:
            n_made = len(made.motions) if _scorable(made) else 0
            _add(outcome, trial_rows, made, scored[cursor : cursor + n_made], seg, fold_index, method, grouping, keep,
                 key, settings.personal_k[0])
            cursor += n_made
        planners = [r for r in trial_rows if r["method"] != HUMAN and not r["reference"] and r["status"] == "ok"]
        if planners:
            min(planners, key=lambda r: r["joint_rmse_deg"])["closest"] = True
        cls = tasks.class_of(seg.key.task)
        for r in trial_rows:
            r["task_class"] = cls
        outcome.rows.extend(trial_rows)
    return outcome


def plan_folds(segments: Sequence[HumanSegment], n_folds: int) -> list[Fold]:
    """Folds of the segments by subject: ``n_folds`` of whole subjects, or leave one subject out
    (``n_folds`` 0, or at least as many folds as subjects)."""
    n_subjects = len({s.key.subject for s in segments})
    return subject_folds([tuple(s.key) for s in segments], None if n_folds == 0 or n_folds >= n_subjects else n_folds)


def capped_personal_k(segments: Sequence[HumanSegment], personal_k: Sequence[int]) -> tuple[tuple[int, ...], str]:
    """``personal_k`` with each ``k`` above the most other repetitions anyone has of a task capped to that count.

    A person with ``n`` segments of a task has ``n - 1`` *other* repetitions to learn from; a ``k``
    above the largest such count in ``segments`` could give no row at all, so it becomes that count
    (values then repeated are listed once). Returns the values and what was capped ("" if nothing;
    unchanged when no one has a second repetition: every trial then gets a stated reason instead).
    """
    per_task = Counter((s.key.subject, s.key.task) for s in segments)
    most = max(per_task.values(), default=1) - 1
    wanted = tuple(int(k) for k in personal_k)
    if most < 1 or max(wanted) <= most:
        return wanted, ""
    capped = tuple(dict.fromkeys(min(k, most) for k in wanted))
    return capped, (f"evaluate.personal_k {list(wanted)}: no person has more than {most} other repetition(s) of a "
                    f"task here, so {', '.join(f'k={k}' for k in wanted if k > most)} became k={most}: "
                    f"k = {list(capped)}")
