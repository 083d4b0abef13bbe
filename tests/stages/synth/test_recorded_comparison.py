"""Synthetic tasks against real recordings (shared/data/ue_adl)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.stages.synth.library import generate_trials, marker_model, task_library
from pipeline.stages.synth.recorded_comparison import PAIRS, comparison_table, recorded_metrics, synthetic_metrics
from testkit.pipeline_helpers import REPO, compose_config

UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"
PRIMARY = ("duration_s", "elbow_excursion_deg", "elbow_peak_speed_deg_s")


@pytest.mark.skipif(not UE_ADL.exists(), reason="shared/data/ue_adl not present")
def test_synthetic_tasks_fall_in_the_recorded_ranges() -> None:
    cfg = compose_config(["dataset.subjects=12"])
    library, model = task_library(cfg), marker_model(cfg)
    tasks = sorted({p.synthetic_task for p in PAIRS})
    trials = []
    for s in range(1, 13):
        pairs = [(t, r) for t in tasks for r in (1, 2, 3)]
        trials += [(t.task, t.q_rad) for t in generate_trials(cfg, s, pairs, library, model)]
    table = comparison_table(recorded_metrics(UE_ADL), synthetic_metrics(trials, 100.0))
    assert set(table["pair"]) == {p.description for p in PAIRS}
    rows = table[table["metric"].isin(PRIMARY)]
    for _, row in rows.iterrows():
        where = f"{row['pair']} / {row['metric']}"
        # Ranges overlap, and the synthetic median lies within the recorded range widened by 1.5x.
        assert row["synthetic_min"] <= row["recorded_max"] and row["synthetic_max"] >= row["recorded_min"], where
        assert row["recorded_min"] / 1.5 <= row["synthetic_median"] <= row["recorded_max"] * 1.5, where


def test_recorded_reader_names_a_folder_without_data(tmp_path: Path) -> None:
    from pipeline.core.vocabulary.errors import DataError

    with pytest.raises(DataError, match=str(tmp_path)):
        recorded_metrics(tmp_path)
