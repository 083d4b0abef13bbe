"""The per-subject stage skeleton shared by calibrate and identify.

Both stages read the raw dataset subject by subject, express the arm markers
in the trunk reference frame, run their math on one subject per worker and
collect what comes back: a result, or a reason the subject was left out. This
module is that skeleton: the selection (:func:`plan_subjects`), the worker
that loads a subject and hands its markers to the stage's pure math function
(:func:`run_subjects`), and the parallel map. The stages keep only what
differs: their math and what they write.
"""

from __future__ import annotations

import logging
import pickle
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

from pipeline.config import Config
from pipeline.config.chest import ChestFrameConfig
from pipeline.core.artifacts.raw import MANIFEST, read_manifest
from pipeline.core.io.files import atomic_path
from pipeline.core.markers.models import MarkerModel
from pipeline.core.markers.subject import SubjectMarkers
from pipeline.core.runs import rrlog
from pipeline.core.runs.context import RunContext, Selection, selection_from_config
from pipeline.core.runs.parallel import map_subjects
from pipeline.core.subjects.loading import check_marker_names, load_subject, marker_model_for
from pipeline.core.vocabulary.errors import PipelineError
from pipeline.core.vocabulary.trials import TrialKey

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SubjectInput:
    """Where one subject's markers are and how to bring them into the trunk frame (picklable).

    Attributes
    ----------
    raw_dir : Path
        The raw dataset, ``data/raw/<dataset>/<key>``.
    subject : int
    tasks : tuple of int
        The selected tasks.
    manifest : dict
        The dataset's manifest (marker set, marker names).
    hand_length_mm : float
        Wrist to hand centre (``arm.hand_length_mm``).
    chest : ChestFrameConfig
        The trunk reference frame's options.
    """

    raw_dir: Path
    subject: int
    tasks: tuple[int, ...]
    manifest: dict[str, Any]
    hand_length_mm: float
    chest: ChestFrameConfig

    def load(self) -> tuple[MarkerModel, SubjectMarkers]:
        """The subject's marker model and its selected trials' chest-frame markers."""
        model = marker_model_for(self.manifest, self.raw_dir, self.subject, self.hand_length_mm, self.chest)
        return model, load_subject(self.raw_dir, self.subject, self.tasks, model, self.chest)


@dataclass(frozen=True)
class SubjectPlan:
    """What a per-subject stage processes.

    Attributes
    ----------
    manifest : dict
    selection : Selection
    inputs : list of SubjectInput
        One per selected subject, in id order.
    logged_keys : frozenset of TrialKey
        The trials the ``rerun`` group selects for the stage's recording (empty when off).
    """

    manifest: dict[str, Any]
    selection: Selection
    inputs: list[SubjectInput]
    logged_keys: frozenset[TrialKey]


def plan_subjects(cfg: Config, ctx: RunContext) -> SubjectPlan:
    """Read the dataset's manifest, check its marker set, resolve the selection and the logged trials."""
    manifest = read_manifest(ctx.raw_dir)
    check_marker_names(manifest, ctx.raw_dir / MANIFEST)
    selection = selection_from_config(cfg.dataset, manifest["subjects"], manifest["tasks"], analysis=False)
    if "trials" in manifest:  # an imported dataset lists the trials it holds (its grid may be uneven)
        subjects, tasks = set(selection.subjects), set(selection.tasks)
        keys = [TrialKey(*map(int, k)) for k in manifest["trials"] if k[0] in subjects and k[1] in tasks]
    else:
        reps = range(1, int(manifest["reps"]) + 1)
        keys = [TrialKey(s, t, r) for s in selection.subjects for t in selection.tasks for r in reps]
    logged = frozenset(TrialKey(*k) for k in rrlog.select_trials(keys, cfg.rerun.trials, cfg.rerun.sample_size)) \
        if cfg.rerun.enabled else frozenset()
    inputs = [
        SubjectInput(ctx.raw_dir, s, tuple(selection.tasks), manifest, float(cfg.arm.hand_length_mm), cfg.chest)
        for s in selection.subjects
    ]
    return SubjectPlan(manifest, selection, inputs, logged)


@dataclass(frozen=True)
class SubjectFailure:
    """A subject whose markers could not be read: it goes to the stage's rejection table."""

    subject: int
    reason: str
    n_trials: int = 0


#: The stage's arguments of one subject, besides its markers: a picklable record (frozen dataclass) of the stage's own.
A = TypeVar("A")


class SubjectOutcome(Protocol):
    """What a stage's math returns for one subject: its outcome names the subject and counts its trials."""

    @property
    def subject(self) -> int: ...

    @property
    def n_trials(self) -> int: ...


#: What the stage's math returns for one subject.
R = TypeVar("R", bound=SubjectOutcome)

#: The stage's pure math for one subject: ``fn(subject, model, markers, args)``.
SubjectMath = Callable[[int, MarkerModel, SubjectMarkers, A], R]


@dataclass(frozen=True)
class SubjectJob(Generic[A]):
    """One subject of a per-subject stage (picklable).

    Attributes
    ----------
    input : SubjectInput
        Where its markers are.
    args : A
        The stage's own arguments for it (settings, its calibration, the trials to log, ...).
    """

    input: SubjectInput
    args: A


@dataclass(frozen=True)
class _Work(Generic[A, R]):
    """What a worker gets: the subject's job and the stage's math."""

    job: SubjectJob[A]
    fn: SubjectMath[A, R]


def _load_and_run(work: _Work[A, R]) -> R | SubjectFailure:
    """Worker: load one subject, then ``fn(subject, model, markers, args)``."""
    inp = work.job.input
    try:
        model, markers = inp.load()
    except PipelineError as exc:
        return SubjectFailure(inp.subject, f"cannot read the subject's markers: {exc}")
    return work.fn(inp.subject, model, markers, work.job.args)


def _checkpoint(folder: Path, subject: int) -> Path:
    return folder / f"subject-{subject:02d}.pickle"


def run_subjects(
    fn: SubjectMath[A, R],
    jobs: Sequence[SubjectJob[A]],
    cfg: Config,
    *,
    desc: str,
    resume_dir: Path | None = None,
) -> Iterator[R | SubjectFailure]:
    """Yield, in subject order, ``fn(subject, model, markers, job.args)`` for each job.

    ``fn`` is the stage's pure math (module level, so workers can pickle it); a
    subject whose markers cannot be read yields a :class:`SubjectFailure`
    instead. Outcomes expose ``n_trials`` for the progress bar.

    With ``resume_dir`` (the runner's per-key folder for an unfinished stage
    output) each subject's outcome is saved there as soon as it arrives
    (atomically), and a subject already saved by an earlier, interrupted run
    with the same settings and inputs is read back instead of recomputed
    (the runner discards the folder when its inputs changed). Only the
    stage's own outcomes are saved: a :class:`SubjectFailure` (its markers
    could not be read) is not, so the subject is tried again on the next run;
    a saved outcome that cannot be read back, or a failure saved by an older
    version, is recomputed. The folder is
    removed when the stage's output is complete.
    """
    # Only which subjects are done is known up front; each saved outcome is read when its turn comes,
    # so a resumed run holds one subject's outcome at a time, as a fresh one does.
    done: set[int] = set()
    if resume_dir is not None:
        done = {job.input.subject for job in jobs if _checkpoint(resume_dir, job.input.subject).exists()}
        if done:
            log.info("%s: resuming, %d of %d subject(s) already done by an interrupted run", desc, len(done), len(jobs))
    todo = [_Work(job, fn) for job in jobs if job.input.subject not in done]
    computed = map_subjects(_load_and_run, todo, cfg.compute, desc=desc, count=_n_trials)
    for job in jobs:
        subject = job.input.subject
        if resume_dir is not None and subject in done:
            saved = _read_checkpoint(_checkpoint(resume_dir, subject))
            if saved is not None and not isinstance(saved, SubjectFailure):
                yield saved
                continue
            log.warning("%s: the saved result of subject %d is %s; recomputing it", desc, subject,
                        "a failure" if saved is not None else "unreadable")
            outcome = _load_and_run(_Work(job, fn))
        else:
            outcome = next(computed)
        if resume_dir is not None and not isinstance(outcome, SubjectFailure):
            with atomic_path(_checkpoint(resume_dir, subject)) as tmp, open(tmp, "wb") as handle:
                pickle.dump(outcome, handle, protocol=pickle.HIGHEST_PROTOCOL)
        yield outcome


def _read_checkpoint(path: Path) -> Any:
    """A saved subject outcome, or None if the file cannot be unpickled (damaged, or of other code)."""
    try:
        with open(path, "rb") as handle:
            return pickle.load(handle)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError):
        return None


def _n_trials(outcome: SubjectOutcome) -> int:
    return outcome.n_trials
