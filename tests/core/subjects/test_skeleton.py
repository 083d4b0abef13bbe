"""The per-subject skeleton: subjects in order, and resuming after a crash without recomputing saved subjects."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pipeline.config import resolve_config
from pipeline.core.subjects.skeleton import SubjectJob, plan_subjects, run_subjects
from testkit.pipeline_helpers import compose_config, context_for

CALLS: list[int] = []


class Crash(Exception):
    pass


@dataclass(frozen=True)
class Outcome:
    subject: int
    n_trials: int
    frames: int


@dataclass(frozen=True)
class Args:
    """The stand-in's arguments: the subject it crashes on, if any."""

    crash_on: int | None = None


def count_frames(subject, model, markers, args: Args) -> Outcome:
    """A stand-in for a stage's math: records the call, may crash."""
    if subject == args.crash_on:
        raise Crash(f"crash on subject {subject}")
    CALLS.append(subject)
    return Outcome(subject, markers.n_trials, len(markers.markers_mm))


def _plan(tiny_dataset, tmp_path):
    cfg = resolve_config(compose_config(["+stage=calibrate", *tiny_dataset.overrides, "rerun=off"]))
    return cfg, plan_subjects(cfg, context_for(cfg, tmp_path / "run"))


def test_subjects_come_back_in_order(tiny_dataset, tmp_path) -> None:
    cfg, plan = _plan(tiny_dataset, tmp_path)
    out = list(run_subjects(count_frames, [SubjectJob(inp, Args()) for inp in plan.inputs], cfg, desc="t"))
    assert [o.subject for o in out] == [1, 2] and all(o.frames > 0 for o in out)


def test_an_interrupted_stage_resumes_without_recomputing_saved_subjects(tiny_dataset, tmp_path) -> None:
    cfg, plan = _plan(tiny_dataset, tmp_path)
    resume = tmp_path / "resume"
    resume.mkdir()
    CALLS.clear()
    crashing = [SubjectJob(inp, Args(crash_on=2)) for inp in plan.inputs]
    with pytest.raises(Crash):
        list(run_subjects(count_frames, crashing, cfg, desc="t", resume_dir=resume))
    assert CALLS == [1] and sorted(p.name for p in resume.iterdir()) == ["subject-01.pickle"]
    CALLS.clear()
    jobs = [SubjectJob(inp, Args()) for inp in plan.inputs]
    out = list(run_subjects(count_frames, jobs, cfg, desc="t", resume_dir=resume))
    assert CALLS == [2]  # subject 1 came from the interrupted run
    assert [o.subject for o in out] == [1, 2]


@dataclass(frozen=True)
class FailOn:
    """The stand-in's arguments: the subject whose markers "cannot be read", if any."""

    fail_on: int | None = None


def fail_or_count(subject, model, markers, args: FailOn):
    """A stand-in that reports a subject failure (as an unreadable subject does) for ``args.fail_on``."""
    from pipeline.core.subjects.skeleton import SubjectFailure

    CALLS.append(subject)
    if subject == args.fail_on:
        return SubjectFailure(subject, "cannot read the subject's markers: damaged")
    return Outcome(subject, markers.n_trials, len(markers.markers_mm))


def test_a_failed_subject_is_not_saved_and_is_tried_again(tiny_dataset, tmp_path) -> None:
    from pipeline.core.subjects.skeleton import SubjectFailure

    cfg, plan = _plan(tiny_dataset, tmp_path)
    resume = tmp_path / "resume"
    resume.mkdir()
    CALLS.clear()
    out = list(run_subjects(fail_or_count, [SubjectJob(inp, FailOn(2)) for inp in plan.inputs], cfg, desc="t",
                            resume_dir=resume))
    assert isinstance(out[1], SubjectFailure)
    assert sorted(p.name for p in resume.iterdir()) == ["subject-01.pickle"]  # the failure is not a result
    CALLS.clear()
    out = list(run_subjects(fail_or_count, [SubjectJob(inp, FailOn()) for inp in plan.inputs], cfg, desc="t",
                            resume_dir=resume))
    assert CALLS == [2] and [type(o).__name__ for o in out] == ["Outcome", "Outcome"]


def test_a_saved_failure_or_an_unreadable_result_is_recomputed(tiny_dataset, tmp_path) -> None:
    import pickle

    from pipeline.core.subjects.skeleton import SubjectFailure

    cfg, plan = _plan(tiny_dataset, tmp_path)
    resume = tmp_path / "resume"
    resume.mkdir()
    (resume / "subject-01.pickle").write_bytes(b"not a pickle")
    # A failure saved by an older version of the skeleton.
    (resume / "subject-02.pickle").write_bytes(pickle.dumps(SubjectFailure(2, "cannot read the subject's markers")))
    CALLS.clear()
    out = list(run_subjects(fail_or_count, [SubjectJob(inp, FailOn()) for inp in plan.inputs], cfg, desc="t",
                            resume_dir=resume))
    assert CALLS == [1, 2] and all(isinstance(o, Outcome) for o in out)
    assert isinstance(pickle.loads((resume / "subject-02.pickle").read_bytes()), Outcome)
