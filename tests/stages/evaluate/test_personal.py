"""fpca_map_personal: the hierarchical update of the population prior with a person's own repetitions."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.methods import (
    FpcaMap,
    PersonCovariances,
    fit_person_covariances,
    fit_score_prior,
    personal_prior,
    project_scores,
    score_vectors,
)
from pipeline.stages.evaluate.protocol import fit_segment_basis
from tests.stages.evaluate.conftest import Q0, Q1
from tests.stages.evaluate.test_floors import _move, _rows, _run, _seg, _settings


def _people(rng, n_people=12, n_reps=6, d=14, between=1.0, within=0.2):
    offsets = rng.normal(0.0, between, (n_people, d))
    z = np.concatenate([o + rng.normal(0.0, within, (n_reps, d)) for o in offsets])
    return z, np.repeat(np.arange(n_people), n_reps), offsets


def _model(d, between, within, mean=None):
    return PersonCovariances(np.zeros(d) if mean is None else mean, between, within, 5, 20, 0.0, 0.0)


def test_many_own_repetitions_recover_the_persons_mean() -> None:
    rng = np.random.default_rng(0)
    d = 14
    a = rng.normal(size=(d, d))
    model = _model(d, a @ a.T + np.eye(d), np.diag(rng.uniform(0.1, 0.5, d)))
    person = rng.normal(0.0, 2.0, d)
    gaps = []
    for k in (1, 10, 100, 10_000):
        own = person + rng.multivariate_normal(np.zeros(d), model.within, size=k)
        prior = personal_prior(model, own)
        gaps.append(np.abs(prior.mean - own.mean(axis=0)).max())
        if k == 10_000:  # the offset is known: the prior is the person's mean with the within-person spread
            np.testing.assert_allclose(prior.cov, model.within, atol=1e-3)
    assert gaps[-1] < 1e-3 and gaps[0] > 10 * gaps[-1]
    assert all(g1 >= g2 for g1, g2 in zip(gaps, gaps[1:], strict=False))


def test_no_between_person_spread_gives_the_population_prior_and_fpca_maps_motion(scores, basis_values) -> None:
    q_bar, alpha = scores
    population = fit_score_prior(q_bar, alpha)
    d = population.mean.size
    model = _model(d, np.zeros((d, d)), population.cov, population.mean)
    own = np.random.default_rng(1).normal(5.0, 1.0, (3, d))  # far from the population: still ignored
    prior = personal_prior(model, own)
    np.testing.assert_array_equal(prior.mean, population.mean)
    np.testing.assert_array_equal(prior.cov, population.cov)
    plain = FpcaMap(population, basis_values)
    t = np.linspace(0.0, 1.1, 90)
    np.testing.assert_allclose(plain.with_prior(prior).generate(Q0, Q1, 1.1, t), plain.generate(Q0, Q1, 1.1, t),
                               atol=1e-12)


def test_covariances_separate_between_and_within_person_spread() -> None:
    z, person, _ = _people(np.random.default_rng(2), n_people=200, n_reps=5, d=3, between=1.0, within=0.3)
    fit = fit_person_covariances(z, person, shrinkage=0.0)
    np.testing.assert_allclose(np.diag(fit.within), 0.09, rtol=0.15)
    np.testing.assert_allclose(np.diag(fit.between), 1.0, rtol=0.25)
    np.testing.assert_allclose(fit.mean, z.mean(axis=0))
    # No person effect: the between-person part is (about) nothing, never negative.
    z0 = np.random.default_rng(3).normal(0.0, 0.3, z.shape)
    fit0 = fit_person_covariances(z0, person, shrinkage=0.0)
    assert np.linalg.eigvalsh(fit0.between).min() >= -1e-12
    assert np.trace(fit0.between) < 0.05 * np.trace(fit0.within)
    with pytest.raises(ValueError, match="two repetitions"):
        fit_person_covariances(z[::5], person[::5])


def test_the_between_scale_multiplies_the_shrunk_between_person_covariance_alone() -> None:
    z, person, offsets = _people(np.random.default_rng(4), n_people=8, n_reps=3, d=5, between=1.0, within=0.3)
    plain = fit_person_covariances(z, person, shrinkage=0.5)
    scaled = fit_person_covariances(z, person, shrinkage=0.5, between_scale=3.0)
    np.testing.assert_allclose(scaled.between, 3.0 * plain.between, rtol=1e-12)
    np.testing.assert_array_equal(scaled.within, plain.within)
    np.testing.assert_array_equal(scaled.mean, plain.mean)
    # More room for the offset: the prior's mean moves further from the population towards the person's own.
    own = offsets[0] + np.random.default_rng(5).normal(0.0, 0.3, (2, 5))
    gap = [np.linalg.norm(personal_prior(m, own).mean - own.mean(axis=0)) for m in (plain, scaled)]
    assert gap[1] < gap[0]
    # 0: nothing is learnt from the person (the prior is the population's mean).
    none = fit_person_covariances(z, person, shrinkage=0.5, between_scale=0.0)
    np.testing.assert_allclose(personal_prior(none, own).mean, none.mean, atol=1e-12)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="between_scale"):
            fit_person_covariances(z, person, between_scale=bad)


def test_projection_gives_the_fpcas_own_training_scores() -> None:
    rng = np.random.default_rng(4)
    grid = np.linspace(0.0, 1.0, _settings("fpca_map").n_samples)
    curves = np.stack([np.stack([np.interp(grid, t / t[-1], q[:, j]) for j in range(7)], axis=1)
                       for t, q in (_move(rng, 1.0) for _ in range(12))])
    basis, q_bar, alpha = fit_segment_basis(curves, _settings("fpca_map"))
    np.testing.assert_allclose(project_scores(basis, curves), score_vectors(q_bar, alpha), atol=1e-12)


def _people_segments(rng, n_people=4, n_reps=5):
    segs = []
    for s in range(1, n_people + 1):
        style = rng.normal(0.0, 0.08, 7)
        for r in range(1, n_reps + 1):
            t, q = _move(rng, 0.9 + 0.05 * r, bump=0.01)
            u = t / t[-1]
            segs.append(_seg(s, 1, r, t, q + np.outer(np.sin(np.pi * u), style)))
    return segs


def test_rows_carry_k_skip_when_too_few_and_never_use_the_scored_trial(monkeypatch) -> None:
    from pipeline.stages.evaluate import methods

    rng = np.random.default_rng(5)
    segs = _people_segments(rng)  # subjects 1-3 train, subject 4 (5 reps) held out
    segs = segs[:-2]  # subject 4 keeps reps 1-3: two others each, so k=4 has no row
    train, test = list(range(15)), list(range(15, 18))
    seen: list[np.ndarray] = []
    real = methods.PersonalFpca.for_person
    monkeypatch.setattr(methods.PersonalFpca, "for_person", lambda self, c: (seen.append(c), real(self, c))[1])
    out = _run(segs, train, test, "fpca_map", "fpca_map_personal")
    rows = [r for r in out.rows if r["method"] == "fpca_map_personal"]
    assert sorted((r["rep"], r["personal_k"]) for r in rows) == [(1, 1), (1, 2), (2, 1), (2, 2), (3, 1), (3, 2)]
    assert all(r["status"] == "ok" and not r["reference"] for r in rows)
    assert all(r["personal_k"] is None for r in out.rows if r["method"] != "fpca_map_personal")
    assert {r["message"] for r in rows if r["rep"] == 2} == {"own repetitions [1] of subject 4",
                                                            "own repetitions [1, 3] of subject 4"}
    assert sorted(out.skipped) == [(TrialKey(4, 1, r), "fpca_map_personal k=4 (per_task)",
                                    "subject 4 has 2 other repetition(s) of task 1, fewer than k=4")
                                   for r in (1, 2, 3)]
    # The curves it learnt from are the held-out person's other repetitions, never the scored one.
    from pipeline.stages.evaluate.protocol import segment_features

    curves = segment_features(segs, _settings("fpca_map_personal")).curves
    for (i, used) in zip([15, 15, 16, 16, 17, 17], seen, strict=True):
        assert not any(np.array_equal(c, curves[i]) for c in used)
        assert all(any(np.array_equal(c, curves[j]) for j in (15, 16, 17)) for c in used)
    for r in rows:  # it meets start and goal
        assert max(r["start_error_rad"], r["goal_error_rad"]) < 1e-9


def test_a_persons_own_style_brings_the_motion_closer() -> None:
    rng = np.random.default_rng(6)
    segs = _people_segments(rng, n_people=6, n_reps=5)
    out = _run(segs, list(range(25)), list(range(25, 30)), "fpca_map", "fpca_map_personal")
    plain = _rows(out, "fpca_map")
    personal = {(r["subject"], r["task"], r["rep"]): r for r in out.rows
                if r["method"] == "fpca_map_personal" and r["personal_k"] == 4}
    assert len(personal) == 5
    assert np.median([personal[k]["joint_rmse_deg"] for k in personal]) < \
        np.median([plain[k]["joint_rmse_deg"] for k in personal])


def test_the_personal_covariances_take_their_own_shrinkage_not_fpca_maps() -> None:
    from dataclasses import replace

    from pipeline.stages.evaluate.folds import Fold
    from pipeline.stages.evaluate.protocol import evaluate_fold, segment_features
    from tests.stages.evaluate.test_floors import _settings

    segs = _people_segments(np.random.default_rng(6), n_people=6, n_reps=5)
    fold = Fold(train=np.arange(25), test=np.arange(25, 30), test_subjects=(6,))

    def personal_rmse(shrinkage: float, personal_shrinkage: float) -> list[float]:
        settings = replace(_settings("fpca_map_personal"), shrinkage=shrinkage, personal_shrinkage=personal_shrinkage)
        out = evaluate_fold(0, fold, segs, segment_features(segs, settings), {}, ("per_task",), settings, 2)
        return [r["joint_rmse_deg"] for r in out.rows if r["method"] == "fpca_map_personal"]

    mine = personal_rmse(0.3, 1.0)
    assert len(mine) == 15  # 5 trials x k = 1, 2, 4
    assert personal_rmse(0.8, 1.0) == mine  # fpca_map's shrinkage does not reach it
    assert not np.allclose(personal_rmse(0.3, 0.3), mine)

    scaled = replace(_settings("fpca_map_personal"), shrinkage=0.3, personal_shrinkage=1.0,
                     personal_between_scale=4.0)
    out = evaluate_fold(0, fold, segs, segment_features(segs, scaled), {}, ("per_task",), scaled, 2)
    assert not np.allclose([r["joint_rmse_deg"] for r in out.rows if r["method"] == "fpca_map_personal"], mine)


def test_results_table_and_report_name_each_k() -> None:
    from pipeline.core.artifacts.evaluate import results_table
    from pipeline.stages.evaluate.report import method_table, ratios
    from pipeline.stages.evaluate.statistics import labels, ratio_table

    rng = np.random.default_rng(7)
    segs = _people_segments(rng, n_people=4, n_reps=3)
    out = _run(segs, list(range(9)), list(range(9, 12)), "fpca_map", "fpca_map_personal", "human_repeat")
    df = results_table(out.rows).to_pandas()
    assert set(df.personal_k.dropna().astype(int)) == {1, 2}
    names = labels(df)
    assert names == ["fpca_map (per_task)", "fpca_map_personal k=1 (per_task)", "fpca_map_personal k=2 (per_task)",
                     "human_repeat"]
    table = ratio_table(df)
    for k in (1, 2):
        name = f"fpca_map_personal k={k} (per_task)"
        mine = df[(df.method == "fpca_map_personal") & (df.personal_k == k)].joint_rmse_deg.median()
        assert table.loc[name, "over_human_repeat"] == pytest.approx(
            mine / df[df.method == "human_repeat"].joint_rmse_deg.median())
    assert any(line.startswith("| fpca_map_personal k=2 (per_task) |") for line in method_table(df))
    assert any(line.startswith("| fpca_map_personal k=1 (per_task) |") for line in ratios(df))


def test_personal_k_above_every_persons_repetitions_is_capped_and_said() -> None:
    from pipeline.stages.evaluate.protocol import capped_personal_k

    rng = np.random.default_rng(8)
    segs = _people_segments(rng, n_people=3, n_reps=3)  # two other repetitions at most
    assert capped_personal_k(segs, (1, 2)) == ((1, 2), "")
    ks, note = capped_personal_k(segs, (1, 2, 4))
    assert ks == (1, 2) and "k=4 became k=2" in note and "evaluate.personal_k [1, 2, 4]" in note
    assert capped_personal_k(segs, (4, 8))[0] == (2,)
    one_each = [s for s in segs if s.key.rep == 1]  # nobody has another repetition: left for the stated reasons
    assert capped_personal_k(one_each, (1, 2)) == ((1, 2), "")
