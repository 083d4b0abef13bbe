"""The plan results contract: records in, the same records out, checked against the manifest."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pipeline.core.artifacts.manifest import manifest_path
from pipeline.core.artifacts.plan import PlanResult, read_results, results_path, results_table, write_results
from pipeline.core.vocabulary.errors import DataError


def _records() -> list[PlanResult]:
    common = {"task": "T1", "n_obstacles": 1, "placement": "paper", "duration_s": 1.5, "basis_window": [0.0, 1.0],
              "time_warp": "linear"}
    planned = PlanResult(**common, variant="exact", status="ok", message="", success=True, M=2,
                         obstacles=[[1.0, 2.0, 3.0, 40.0]], min_distance_mm=[45.0], cost_by_M=[2.0, 1.0],
                         fallback_joints=[3], speed_peaks=[1] * 7)
    failed = PlanResult(**common, variant="penalty", status="failed", message="obstacle 1 contains the shoulder")
    return [planned, failed]


def test_results_round_trip_as_records(tmp_path) -> None:
    records = _records()
    table = write_results(records, tmp_path)
    assert table.num_rows == 2 and manifest_path(results_path(tmp_path)).exists()
    back = read_results(tmp_path)
    assert [r.key for r in back] == [r.key for r in records]
    assert back[0].obstacles == [[1.0, 2.0, 3.0, 40.0]] and back[0].fallback_joints == [3] and back[0].M == 2
    assert back[1].message == records[1].message and back[1].M == 0 and math.isnan(back[1].runtime_s)
    pd.testing.assert_frame_equal(results_table(back).to_pandas(), table.to_pandas())  # NaN == NaN here


def test_results_without_manifest_or_with_missing_rows_are_refused(tmp_path) -> None:
    write_results(_records(), tmp_path)
    manifest_path(results_path(tmp_path)).unlink()
    with pytest.raises(DataError, match="no manifest"):
        read_results(tmp_path)
    write_results(_records(), tmp_path / "b")
    from pipeline.core.io.files import write_table

    write_table(results_table(_records()[:1]), results_path(tmp_path / "b"))  # a truncated table
    with pytest.raises(DataError, match="1 rows, its manifest says 2"):
        read_results(tmp_path / "b")
