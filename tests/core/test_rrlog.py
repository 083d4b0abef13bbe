"""Rerun helpers (pipeline.core.rrlog): real .rrd files, read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.core import rrlog


def test_sample_is_deterministic_and_spread_out() -> None:
    keys = [(s, t, r) for s in (1, 2, 3) for t in (1, 2, 3, 4) for r in (1, 2)]
    chosen = rrlog.select_trials(keys, "sample", 4)
    assert chosen == rrlog.select_trials(list(reversed(keys)), "sample", 4)
    assert len(chosen) == 4 and {k[0] for k in chosen} == {1, 2, 3}
    assert rrlog.select_trials(keys, "all", 4) == sorted(keys)
    assert rrlog.select_trials(keys, "sample", 0) == []
    with pytest.raises(ValueError, match="rerun.trials"):
        rrlog.select_trials(keys, "some", 4)


def test_recording_holds_points_chains_and_series(tmp_path: Path) -> None:
    path = tmp_path / "x.rrd"
    t = np.arange(50) / 100.0
    points = np.random.default_rng(0).normal(size=(50, 5, 3))
    points[10, 2] = np.nan  # an occluded marker drops out of its frame
    with rrlog.recording(path, "test", blueprint=rrlog.trial_blueprint()) as rec:
        end = rrlog.log_trial(rec, "s01/t02/r1", 0.0, t, markers_mm={"arm": points},
                              skeleton_mm={"skeleton": points[:, :4]}, series={"joints": (points[:, 0], ["a", "b", "c"])})
    assert end > t[-1]
    entities = rrlog.recording_entities(path)
    assert entities["/s01/t02/r1/markers/arm"] == 50 + 1  # 50 frames and the clear at the end
    assert "/s01/t02/r1/skeleton" in entities and "/s01/t02/r1/joints/c" in entities
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]


def test_a_crash_leaves_no_recording(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError):
        with rrlog.recording(tmp_path / "y.rrd", "test") as rec:
            rec.log("p", rrlog.rr.Points3D([[0, 0, 0]]))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_run_s_recordings_share_one_recording_and_application_id(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    try:
        rid = rrlog.set_run(rrlog.run_recording_id({"fpca": "k1"}, {"trials": "sample"}))
        for name in ("a.rrd", "b.rrd"):
            with rrlog.recording(tmp_path / name) as rec:
                rec.log("p", rrlog.rr.Points3D([[0, 0, 0]]))
    finally:
        rrlog.set_run(None)
    stores = [RrdReader(str(tmp_path / n)).recordings()[0] for n in ("a.rrd", "b.rrd")]
    assert {(s.application_id, s.recording_id) for s in stores} == {(rrlog.APPLICATION_ID, rid)}


def test_run_recording_id_names_the_run_s_outputs_and_rerun_settings() -> None:
    rid = rrlog.run_recording_id({"calibrate": "k1", "fpca": "k2"}, {"trials": "sample", "sample_size": 4})
    assert rid == rrlog.run_recording_id({"fpca": "k2", "calibrate": "k1"}, {"sample_size": 4, "trials": "sample"})
    assert rid != rrlog.run_recording_id({"calibrate": "k1", "fpca": "k3"}, {"trials": "sample", "sample_size": 4})
    assert rid != rrlog.run_recording_id({"calibrate": "k1", "fpca": "k2"}, {"trials": "all", "sample_size": 4})
    assert rid != rrlog.run_recording_id({"calibrate": "k1"}, {"trials": "sample", "sample_size": 4})
