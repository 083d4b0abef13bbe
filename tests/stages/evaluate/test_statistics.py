"""The evaluation's summary tables on hand-made result rows: per task and joint, ratios, paired Wilcoxon tests."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import wilcoxon

from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.stages.evaluate.report import wilcoxon_table
from pipeline.stages.evaluate.statistics import median_table, paired_tests, per_joint_table, ratio_table

#: (method, basis) of the hand-made rows, and each one's offset over the base RMSE (deg).
METHODS = (("fpca_map", "per_task", 0.0), ("min_jerk", "", 1.0), ("promp", "per_task", 2.0),
           ("human_repeat", "", -0.5))


def _rows(n_trials: int = 12, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_trials):
        subject, task, rep = 1 + i % 3, (9, 12)[i % 2], 1 + i // 6
        base = rng.uniform(3.0, 6.0)
        rows.append({"method": "human", "basis": "", "subject": subject, "task": task, "rep": rep,
                     "task_class": "x", "status": "ok", "joint_rmse_deg": 0.0, "hand_rmse_mm": 0.0,
                     **{f"joint_rmse_{q}_deg": 0.0 for q in JOINT_COLUMNS}})
        for method, basis, offset in METHODS:
            value = base + offset + rng.normal(0, 0.1)
            rows.append({"method": method, "basis": basis, "subject": subject, "task": task, "rep": rep,
                         "task_class": "transitive" if task == 12 else "intransitive", "status": "ok",
                         "joint_rmse_deg": value, "hand_rmse_mm": 10 * value,
                         **{f"joint_rmse_{q}_deg": value + j for j, q in enumerate(JOINT_COLUMNS)}})
    return pd.DataFrame(rows)


def test_wilcoxon_table_has_every_pair_and_scipys_p_values() -> None:
    df = _rows()
    tests = paired_tests(df)
    labels = ["fpca_map (per_task)", "min_jerk", "promp (per_task)", "human_repeat"]
    assert len(tests) == len(labels) * (len(labels) - 1) // 2
    assert list(zip(tests.a, tests.b, strict=True))[:3] == [(labels[0], labels[1]), (labels[0], labels[2]),
                                                            (labels[0], labels[3])]
    ok = df[df.method != "human"]
    for r in tests.itertuples():
        def values(name):
            m, _, b = name.partition(" (")
            g = ok[(ok.method == m) & (ok.basis == b.rstrip(")"))].sort_values(["subject", "task", "rep"])
            return g.joint_rmse_deg.to_numpy()
        x, y = values(r.a), values(r.b)
        assert r.n_pairs == 12
        assert r.p_value == pytest.approx(wilcoxon(x, y).pvalue, rel=1e-12)
        assert r.median_difference == pytest.approx(np.median(x - y), rel=1e-12)
    lines = wilcoxon_table(df)
    assert len(lines) == 2 + len(tests)


def test_a_method_closer_on_every_trial_has_the_exact_two_sided_p() -> None:
    tests = paired_tests(_rows(n_trials=10))
    row = tests[(tests.a == "fpca_map (per_task)") & (tests.b == "min_jerk")].iloc[0]
    # fpca_map is ~1 deg closer on all 10 trials: the exact two-sided p is 2 / 2^10.
    assert row.median_difference == pytest.approx(-1.0, abs=0.2)
    assert row.p_value == pytest.approx(2.0 / 2**10, rel=1e-12)


def test_a_pair_without_differences_has_no_p_value() -> None:
    df = _rows(n_trials=6)
    same = df[df.method == "min_jerk"].assign(method="linear")
    tests = paired_tests(pd.concat([df, same]))
    row = tests[(tests.a == "min_jerk") & (tests.b == "linear")].iloc[0]
    assert row.n_pairs == 6 and row.median_difference == 0.0 and np.isnan(row.p_value)


def test_per_task_joint_and_ratio_tables_recomputed() -> None:
    df = _rows()
    ok = df[df.method != "human"]
    per_task = median_table(df, "task")
    assert list(per_task.columns) == [9, 12]
    assert list(per_task.index) == ["fpca_map (per_task)", "min_jerk", "promp (per_task)", "human_repeat"]
    for task in (9, 12):
        g = ok[(ok.method == "min_jerk") & (ok.task == task)]
        assert per_task.loc["min_jerk", task] == pytest.approx(g.joint_rmse_deg.median())
        assert per_task.attrs["n"].loc["min_jerk", task] == len(g)
    hand = median_table(df, "task", "hand_rmse_mm")
    assert hand.loc["promp (per_task)", 9] == pytest.approx(10 * per_task.loc["promp (per_task)", 9])
    joints = per_joint_table(df)
    assert list(joints.columns) == list(JOINT_COLUMNS)
    g = ok[ok.method == "fpca_map"]
    np.testing.assert_allclose(joints.loc["fpca_map (per_task)"].to_numpy(float),
                               [g[f"joint_rmse_{q}_deg"].median() for q in JOINT_COLUMNS])
    ratios = ratio_table(df)
    med = ok.groupby("method").joint_rmse_deg.median()
    assert ratios.loc["fpca_map (per_task)", "over_human_repeat"] == pytest.approx(med.fpca_map / med.human_repeat)
    assert ratios.loc["fpca_map (per_task)", "over_promp"] == pytest.approx(med.fpca_map / med.promp)
    assert ratios.loc["min_jerk", "over_min_jerk"] == pytest.approx(1.0)
