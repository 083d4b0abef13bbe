"""The normalize contract (pipeline.core.artifacts.normalized): normalized.parquet and its manifest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_array_equal

from pipeline.core.artifacts.normalized import (
    NORMALIZED_SCHEMA,
    NormalizedCurves,
    normalized_path,
    read_normalized,
    write_normalized,
)
from pipeline.core.errors import DataError, MissingInputError
from pipeline.core.trials import TrialKey


def _curves(rng: np.random.Generator, n: int = 3, k: int = 20) -> NormalizedCurves:
    return NormalizedCurves(
        keys=[TrialKey(1, 1, r) for r in range(1, n + 1)],
        t_norm=np.linspace(0, 1, k),
        curves=rng.normal(size=(n, k, 7)),
        stretch=rng.uniform(0.8, 1.2, n),
        shift_s=rng.normal(size=n),
        reference_duration_s=np.full(n, 3.0),
        rms_rad=np.array([0.01, np.nan, 0.02])[:n],
    )


def test_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _curves(rng)
    path = write_normalized(data, tmp_path)
    assert path == normalized_path(tmp_path) and pq.read_schema(path).equals(NORMALIZED_SCHEMA)
    assert (tmp_path / "normalized.parquet.manifest.json").exists()
    back = read_normalized(tmp_path)
    assert back.keys == data.keys and all(isinstance(k, TrialKey) for k in back.keys)
    for name in ("t_norm", "curves", "stretch", "shift_s", "reference_duration_s", "rms_rad"):
        assert_array_equal(getattr(back, name), getattr(data, name))


def test_missing_truncated_or_unlisted_files_are_errors(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(MissingInputError, match=r"\+stage=normalize"):
        read_normalized(tmp_path)
    write_normalized(_curves(rng), tmp_path)
    table = pq.read_table(normalized_path(tmp_path))
    pq.write_table(table.slice(0, table.num_rows - 20), normalized_path(tmp_path))
    with pytest.raises(DataError, match="its manifest says 60"):
        read_normalized(tmp_path)
    (tmp_path / "normalized.parquet.manifest.json").unlink()
    with pytest.raises(DataError, match="no manifest"):
        read_normalized(tmp_path)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"curves must have shape \(2, 5, 7\)"):
        NormalizedCurves([TrialKey(1, 1, 1), TrialKey(1, 1, 2)], np.linspace(0, 1, 5), np.zeros((2, 5, 6)),
                         np.ones(2), np.zeros(2), np.ones(2), np.zeros(2))
