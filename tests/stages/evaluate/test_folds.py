"""Subject folds: a subject is never on both sides."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.config import resolve_config
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.folds import Fold, fold_parts, subject_folds
from pipeline.stages.evaluate.protocol import ModelSettings, evaluate_fold, segment_features
from testkit.human_segments import human_segments
from testkit.joint_curves import compose_config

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


def test_fold_parts_split_the_held_out_trials_by_whole_tasks() -> None:
    keys = [TrialKey(s, t, r) for s in (1, 2, 3) for t in (1, 2, 3, 4, 5) for r in range(1, 1 + t % 3 + 1)]
    fold = subject_folds([tuple(k) for k in keys], None)[0]  # subject 1 held out
    parts = fold_parts(fold, keys, 3)
    assert len(parts) == 3
    held = np.concatenate([p.test for p in parts])
    assert sorted(held.tolist()) == fold.test.tolist()  # every held-out trial once
    tasks = [{keys[i].task for i in p.test} for p in parts]
    assert all(a.isdisjoint(b) for i, a in enumerate(tasks) for b in tasks[i + 1 :])  # a task in one part only
    assert all(np.array_equal(p.train, fold.train) and p.test_subjects == fold.test_subjects for p in parts)
    sizes = sorted(p.test.size for p in parts)
    assert sizes[-1] - sizes[0] <= 3  # balanced: largest task first, each to the lightest part
    assert fold_parts(fold, keys, 1) == [fold]
    assert len(fold_parts(fold, keys, 99)) == 5  # never more parts than tasks


def test_a_fold_scored_in_parts_gives_the_rows_of_the_whole_fold() -> None:
    segs = human_segments((1, 2, 3), (1, 2, 3, 4), reps=3, seed=4)
    cfg = resolve_config(compose_config(["+stage=evaluate", "evaluate.n_components=2", "evaluate.personal_k=[1,2]"]))
    settings = ModelSettings.from_config(cfg.evaluate, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, 0)
    features = segment_features(segs, settings)
    keys = [s.key for s in segs]
    fold = subject_folds([tuple(k) for k in keys], None)[1]

    def run(f: Fold):
        return evaluate_fold(1, f, segs, features, {}, ("per_task", "global"), settings, 3)

    whole = run(fold)
    parts = [run(p) for p in fold_parts(fold, keys, 2)]

    def order(rows):
        return sorted(rows, key=lambda r: (r["subject"], r["task"], r["rep"], r["method"], r["basis"],
                                           r["personal_k"] or 0))

    assert pd.DataFrame(order(whole.rows)).equals(pd.DataFrame(order([r for p in parts for r in p.rows])))
    assert sorted(whole.skipped) == sorted(s for p in parts for s in p.skipped)
