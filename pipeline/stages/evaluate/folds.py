"""Cross-validation folds by subject: a subject's trials are never on both sides.

A method learned from human motion (the fPCA prior, the ProMP) is scored on
trials of subjects it has not seen. ``n_folds=None`` is leave-one-subject-out
(one fold per subject, :class:`sklearn.model_selection.LeaveOneGroupOut`);
an integer ``k`` gives ``k`` folds of whole subjects
(:class:`sklearn.model_selection.GroupKFold`: deterministic, folds balanced
by trial count). Folds are listed in a fixed order (LOSO: by subject id).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.model_selection import GroupKFold, LeaveOneGroupOut

from pipeline.core.vocabulary.trials import TrialKey, as_key


@dataclass(frozen=True)
class Fold:
    """One split of the trials.

    Attributes
    ----------
    train, test : array of int, shape (n_train,), (n_test,)
        Indices into the list of keys, ascending.
    test_subjects : tuple of int
        The subjects held out.
    """

    train: np.ndarray
    test: np.ndarray
    test_subjects: tuple[int, ...]


def subject_folds(keys: Sequence[Sequence[int]], n_folds: int | None = None) -> list[Fold]:
    """Folds of trial keys ``(subject, task, rep)`` grouped by subject.

    Parameters
    ----------
    keys : sequence of (subject, task, rep), length n_trials
    n_folds : int or None
        ``None``: leave one subject out; ``k >= 2``: ``k`` folds of whole subjects.

    Returns
    -------
    list of Fold

    Raises
    ------
    ValueError
        Fewer than two subjects, ``n_folds < 2`` or more folds than subjects.
    """
    trial_keys: list[TrialKey] = [as_key(k) for k in keys]
    subjects = np.array([k.subject for k in trial_keys], dtype=int)
    unique = np.unique(subjects)
    if unique.size < 2:
        raise ValueError(f"subject folds need at least two subjects, got {unique.size} ({unique.tolist()})")
    if n_folds is None:
        splitter = LeaveOneGroupOut()
    else:
        if n_folds < 2:
            raise ValueError(f"n_folds must be at least 2 (or None for leave-one-subject-out), got {n_folds}")
        if n_folds > unique.size:
            raise ValueError(f"{n_folds} folds but only {unique.size} subjects")
        splitter = GroupKFold(n_splits=n_folds)
    index = np.zeros((subjects.size, 1))
    folds = []
    for train, test in splitter.split(index, groups=subjects):
        held = tuple(int(s) for s in np.unique(subjects[test]))
        assert not set(held) & set(subjects[train].tolist())
        folds.append(Fold(train=np.sort(train), test=np.sort(test), test_subjects=held))
    return sorted(folds, key=lambda f: f.test_subjects)


def fold_parts(fold: Fold, keys: Sequence[Sequence[int]], n_parts: int) -> list[Fold]:
    """``fold`` with its held-out trials split into at most ``n_parts`` parts of whole tasks, same training side.

    A part holds every held-out trial of its tasks, so what is scored against a held-out person's
    other repetitions of a task stays in one part. Tasks go to parts largest first, each to the part
    with the fewest trials so far (parts of about equal work, so parallel workers finish together).
    ``keys`` are the trial keys ``(subject, task, rep)`` the fold's indices point into.
    """
    tasks = np.array([int(keys[i][1]) for i in fold.test], dtype=int)
    unique, counts = np.unique(tasks, return_counts=True)
    n = max(1, min(int(n_parts), unique.size))
    if n == 1:
        return [fold]
    load = np.zeros(n, dtype=int)
    part_of_task: dict[int, int] = {}
    for i in np.argsort(-counts, kind="stable"):
        p = int(np.argmin(load))
        part_of_task[int(unique[i])] = p
        load[p] += counts[i]
    owner = np.array([part_of_task[int(t)] for t in tasks], dtype=int)
    return [Fold(train=fold.train, test=fold.test[owner == p], test_subjects=fold.test_subjects) for p in range(n)]
