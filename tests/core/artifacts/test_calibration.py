"""The calibration's diagnosis tables (pipeline.core.artifacts.calibration): written, read back, checked."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.core.artifacts.calibration import RESIDUALS_FILE, SWAPS_FILE, read_diagnoses, write_diagnoses
from pipeline.core.vocabulary.errors import DataError, MissingInputError

RESIDUAL = {"subject": 2, "task": 12, "rep": 1, "marker": "RUAR1", "n_samples": 3, "n_outliers": 1,
            "residual_rms_mm": 9.5, "calibrated": False}
SWAP = {"subject": 2, "task": 12, "rep": 1, "cluster": "upper_arm", "markers": "RUAR1,RUAR2,RUAR3,RUAR4",
        "permutation": "RUAR1<->RUAR3", "n_frames": 80, "n_frames_total": 400, "before_mm": 31.0, "after_mm": 0.6}


def test_diagnoses_round_trip_sorted_by_trial(tmp_path: Path) -> None:
    first = {**RESIDUAL, "subject": 1, "task": 9}
    unexplained = {**SWAP, "permutation": None}
    write_diagnoses([RESIDUAL, first], [unexplained], tmp_path)
    residuals, swaps = read_diagnoses(tmp_path)
    assert residuals.to_pylist() == [first, RESIDUAL]
    assert swaps.to_pylist() == [unexplained]


def test_empty_tables_are_written_and_a_missing_or_truncated_one_is_named(tmp_path: Path) -> None:
    write_diagnoses([], [], tmp_path)
    residuals, swaps = read_diagnoses(tmp_path)
    assert residuals.num_rows == swaps.num_rows == 0
    write_diagnoses([RESIDUAL], [SWAP], tmp_path)
    (tmp_path / SWAPS_FILE).rename(tmp_path / "kept.parquet")
    with pytest.raises(MissingInputError, match=rf"{SWAPS_FILE}; run `python -m pipeline \+stage=calibrate`"):
        read_diagnoses(tmp_path)
    (tmp_path / "kept.parquet").rename(tmp_path / SWAPS_FILE)
    write_diagnoses([], [], tmp_path / "other")
    (tmp_path / "other" / RESIDUALS_FILE).replace(tmp_path / RESIDUALS_FILE)  # the manifest still says one row
    with pytest.raises(DataError, match=RESIDUALS_FILE):
        read_diagnoses(tmp_path)
