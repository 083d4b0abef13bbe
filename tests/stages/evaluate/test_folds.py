"""Subject folds: a subject is never on both sides."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.folds import subject_folds

KEYS = [TrialKey(s, t, r) for s in (1, 2, 3, 5, 8) for t in (1, 6, 12) for r in (1, 2)] + [TrialKey(8, 30, 3)]


@pytest.mark.parametrize("n_folds", [None, 2, 3, 5])
def test_folds_keep_subjects_on_one_side(n_folds) -> None:
    folds = subject_folds(KEYS, n_folds)
    assert len(folds) == (5 if n_folds is None else n_folds)
    subj = np.array([k.subject for k in KEYS])
    tested = np.concatenate([f.test for f in folds])
    assert sorted(tested.tolist()) == list(range(len(KEYS)))  # every trial tested exactly once
    for f in folds:
        assert not set(subj[f.train]) & set(subj[f.test])
        assert set(subj[f.test]) == set(f.test_subjects)
        assert f.train.size + f.test.size == len(KEYS)


def test_leave_one_subject_out_order() -> None:
    assert [f.test_subjects for f in subject_folds(KEYS)] == [(1,), (2,), (3,), (5,), (8,)]


def test_fold_errors() -> None:
    with pytest.raises(ValueError, match="at least two subjects"):
        subject_folds([(4, 1, 1), (4, 2, 1)])
    with pytest.raises(ValueError, match="6 folds but only 5 subjects"):
        subject_folds(KEYS, 6)
    with pytest.raises(ValueError, match="at least 2"):
        subject_folds(KEYS, 1)
