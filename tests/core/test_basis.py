"""The functional-basis Parquet format (pipeline.core.basis)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_array_equal

from pipeline.core.basis import BASIS_FILE, FunctionalBasis, read_basis, write_basis
from pipeline.core.errors import DataError, MissingInputError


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
