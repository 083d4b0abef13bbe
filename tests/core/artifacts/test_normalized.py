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
    normalized_writer,
    read_normalized,
    write_normalized,
)
from pipeline.core.vocabulary.errors import DataError, MissingInputError
from pipeline.core.vocabulary.trials import TrialKey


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


def _many(rng: np.random.Generator, n_subjects: int, per_subject: int, k: int = 6) -> NormalizedCurves:
    keys = [TrialKey(s, t, 1) for s in range(1, n_subjects + 1) for t in range(1, per_subject + 1)]
    n = len(keys)
    return NormalizedCurves(keys=keys, t_norm=np.linspace(0, 1, k), curves=rng.normal(size=(n, k, 7)),
                            stretch=rng.uniform(0.8, 1.2, n), shift_s=rng.normal(size=n),
                            reference_duration_s=rng.uniform(2, 4, n), rms_rad=rng.uniform(0, 0.1, n))


def _part(data: NormalizedCurves, rows: slice) -> NormalizedCurves:
    return NormalizedCurves(keys=data.keys[rows], t_norm=data.t_norm, curves=data.curves[rows],
                            stretch=data.stretch[rows], shift_s=data.shift_s[rows],
                            reference_duration_s=data.reference_duration_s[rows], rms_rad=data.rms_rad[rows])


def test_written_batch_by_batch_the_file_has_the_bytes_of_one_written_whole(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """Batches that do not fall on row-group boundaries (500 trials) give the same file, row groups and manifest."""
    data = _many(rng, n_subjects=13, per_subject=90)  # 1170 trials: row groups of 500, 500, 170
    whole = write_normalized(data, tmp_path / "whole")
    with normalized_writer(tmp_path / "batches") as sink:
        for start in range(0, len(data.keys), 270):
            sink.write(_part(data, slice(start, start + 270)))
    batches = normalized_path(tmp_path / "batches")
    assert batches.read_bytes() == whole.read_bytes()
    assert pq.ParquetFile(batches).metadata.num_row_groups == 3
    manifest = (tmp_path / "batches" / "normalized.parquet.manifest.json").read_text()
    assert manifest == (tmp_path / "whole" / "normalized.parquet.manifest.json").read_text()
    assert '"13": 540' in manifest


def test_batches_out_of_key_order_are_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _many(rng, n_subjects=2, per_subject=3)
    with pytest.raises(ValueError, match="key order"), normalized_writer(tmp_path) as sink:
        sink.write(_part(data, slice(3, 6)))
        sink.write(_part(data, slice(0, 3)))
    assert not normalized_path(tmp_path).exists()


def test_reading_a_selection_keeps_only_its_trials(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _many(rng, n_subjects=12, per_subject=50)  # 600 trials, two row groups
    write_normalized(data, tmp_path)
    back = read_normalized(tmp_path, subjects=[2, 11], tasks=[3, 4, 49])
    chosen = [i for i, k in enumerate(data.keys) if k.subject in (2, 11) and k.task in (3, 4, 49)]
    assert back.keys == [data.keys[i] for i in chosen]
    assert_array_equal(back.curves, data.curves[chosen])
    assert_array_equal(back.reference_duration_s, data.reference_duration_s[chosen])
    assert_array_equal(read_normalized(tmp_path).curves, data.curves)


def test_a_file_not_in_key_order_is_read_sorted(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _curves(rng)
    write_normalized(data, tmp_path)
    path = normalized_path(tmp_path)
    table = pq.read_table(path)
    pq.write_table(table.take(np.arange(table.num_rows)[::-1]), path)  # same rows, reversed
    back = read_normalized(tmp_path)
    assert back.keys == data.keys
    assert_array_equal(back.curves, data.curves)
