"""The raw dataset reader (pipeline.core.artifacts.raw)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from pipeline.core.artifacts.raw import MARKERS, read_manifest, read_subject_trials, trial_keys, trials_from_table
from pipeline.core.vocabulary.errors import DataError, MissingInputError

NAMES = ("a", "b")


def _table(rows: list[tuple[int, int, int, int, str, float]]) -> pa.Table:
    subject, task, rep, frame, marker, x = map(list, zip(*rows, strict=True))
    return pa.table({
        "subject": pa.array(subject, pa.int16()), "task": pa.array(task, pa.int8()), "rep": pa.array(rep, pa.int8()),
        "frame": pa.array(frame, pa.int32()), "time_s": pa.array([f / 100 for f in frame]),
        "marker": pa.array(marker).dictionary_encode().cast(pa.dictionary(pa.int8(), pa.string())),
        "x_mm": pa.array(x, pa.float32()), "y_mm": pa.array(x, pa.float32()), "z_mm": pa.array(x, pa.float32()),
    }, schema=MARKERS)


def test_long_rows_become_per_trial_arrays() -> None:
    rows = [(1, 2, 1, f, m, 10 * f + i) for f in range(3) for i, m in enumerate(NAMES)]
    rows += [(1, 1, 1, 0, "a", np.nan), (1, 1, 1, 0, "b", 5.0)]
    trials = trials_from_table(_table(rows), NAMES)
    assert [t.key for t in trials] == [(1, 1, 1), (1, 2, 1)]  # sorted by key
    assert trials[1].markers_mm.shape == (3, 2, 3)
    np.testing.assert_array_equal(trials[1].select(("b",))[:, 0, 0], [1, 11, 21])
    assert np.isnan(trials[0].markers_mm[0, 0]).all()
    assert trial_keys(_table(rows)) == [(1, 1, 1), (1, 2, 1)]


def test_misordered_or_incomplete_rows_name_the_trial() -> None:
    swapped = [(1, 2, 1, 0, "b", 0.0), (1, 2, 1, 0, "a", 0.0)]
    with pytest.raises(DataError, match=r"trial \(1, 2, 1\) rows are not ordered"):
        trials_from_table(_table(swapped), NAMES)
    with pytest.raises(DataError, match=r"trial \(1, 2, 1\) has 3 rows"):
        trials_from_table(_table([(1, 2, 1, 0, "a", 0.0), (1, 2, 1, 0, "b", 0.0), (1, 2, 1, 1, "a", 0.0)]), NAMES)


def test_missing_dataset_names_the_synth_stage(tmp_path: Path) -> None:
    with pytest.raises(MissingInputError, match=r"\+stage=synth"):
        read_manifest(tmp_path)
    with pytest.raises(MissingInputError, match=r"\+stage=synth"):
        read_subject_trials(tmp_path, 1)
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(DataError, match="unknown dataset format"):
        read_manifest(tmp_path)
