"""The fpca contract (pipeline.core.artifacts.fpca): basis, variance and scores files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_array_equal

from pipeline.core.artifacts.fpca import (
    BASIS_FILE,
    SCORES_FILE,
    FunctionalBasis,
    TrialScores,
    fpca_folder,
    read_basis,
    read_scores,
    write_basis,
    write_scores,
)
from pipeline.core.vocabulary.errors import DataError, MissingInputError
from pipeline.core.vocabulary.trials import TrialKey


def _basis(rng: np.random.Generator, n: int = 50, s: int = 4) -> FunctionalBasis:
    return FunctionalBasis(np.linspace(0, 1, n), rng.normal(size=(7, n)), rng.normal(size=(7, s, n)),
                           rng.uniform(size=(7, s)))


def test_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    b = _basis(rng)
    write_basis(b, tmp_path)
    back = read_basis(tmp_path)
    for name in ("t_norm", "mean_rad", "components", "explained_variance_ratio"):
        assert_array_equal(getattr(back, name), getattr(b, name))
    table = pq.read_table(tmp_path / BASIS_FILE)
    assert table.column_names == ["joint", "component", "sample", "t_norm", "value"]
    assert sorted(set(table.column("component").to_pylist())) == [0, 1, 2, 3, 4]  # 0 is S_0


def test_bad_bases_are_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(ValueError, match="non-finite"):
        FunctionalBasis(np.linspace(0, 1, 5), np.full((7, 5), np.nan), np.zeros((7, 2, 5)), np.zeros((7, 2)))
    with pytest.raises(ValueError, match=r"shape \(7, 5\)"):
        FunctionalBasis(np.linspace(0, 1, 5), np.zeros((6, 5)), np.zeros((7, 2, 5)), np.zeros((7, 2)))
    with pytest.raises(MissingInputError, match=r"\+stage=fpca"):
        read_basis(tmp_path)
    write_basis(_basis(rng), tmp_path)
    table = pq.read_table(tmp_path / BASIS_FILE)
    pq.write_table(table.slice(0, table.num_rows - 1), tmp_path / BASIS_FILE)
    with pytest.raises(DataError, match="is not 7 joints x 5 components"):
        read_basis(tmp_path)


def test_a_missing_or_disagreeing_manifest_is_an_error(tmp_path: Path, rng: np.random.Generator) -> None:
    write_basis(_basis(rng), tmp_path)
    (tmp_path / "variance.parquet.manifest.json").unlink()
    with pytest.raises(DataError, match=r"no manifest.*\+stage=fpca"):
        read_basis(tmp_path)


def test_scores_round_trip_in_key_then_joint_order(tmp_path: Path, rng: np.random.Generator) -> None:
    keys = [TrialKey(2, 1, 1), TrialKey(1, 12, 2), TrialKey(1, 1, 1)]
    scores = TrialScores(keys=keys, q_bar=rng.normal(size=(3, 7)), alpha=rng.normal(size=(3, 7, 4)))
    folder = fpca_folder(tmp_path, "all")
    write_scores(scores, folder)
    table = pq.read_table(folder / SCORES_FILE)
    assert table.column_names == [
        "subject", "task", "rep", "joint", "q_bar", "alpha_1", "alpha_2", "alpha_3", "alpha_4",
    ]
    assert (table.column("subject").to_pylist()[::7] == [1, 1, 2]
            and table.column("joint").to_pylist()[:7] == list(range(1, 8)))
    back = read_scores(folder)
    order = [2, 1, 0]  # key order
    assert back.keys == [keys[i] for i in order]
    assert_array_equal(back.q_bar, scores.q_bar[order])
    assert_array_equal(back.alpha, scores.alpha[order])
