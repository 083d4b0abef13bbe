"""Rerun helpers (pipeline.core.runs.rrlog): real .rrd files, read back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rerun as rr

from pipeline.core.runs import rrlog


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
                              skeleton_mm={"skeleton": points[:, :4]},
                              series={"joints": (points[:, 0], ["a", "b", "c"])})
    assert end > t[-1]
    entities = rrlog.recording_entities(path)
    assert entities["/s01/t02/r1/markers/arm"] == 50 + 1  # 50 frames and the clear at the end
    assert "/s01/t02/r1/skeleton" in entities and "/s01/t02/r1/joints/c" in entities
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]


def test_a_crash_leaves_no_recording(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), rrlog.recording(tmp_path / "y.rrd", "test") as rec:
        rec.log("p", rr.Points3D([[0, 0, 0]]))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_run_s_recordings_share_one_recording_and_application_id(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    try:
        rid = rrlog.set_run(rrlog.run_recording_id({"fpca": "k1"}, {"trials": "sample"}))
        for name in ("a.rrd", "b.rrd"):
            with rrlog.recording(tmp_path / name) as rec:
                rec.log("p", rr.Points3D([[0, 0, 0]]))
    finally:
        rrlog.set_run(None)
    stores = [RrdReader(str(tmp_path / n)).recordings()[0] for n in ("a.rrd", "b.rrd")]
    assert {(s.application_id, s.recording_id) for s in stores} == {(rrlog.APPLICATION_ID, rid)}
    assert rrlog.recording_stamp(tmp_path / "a.rrd") == (rrlog.APPLICATION_ID, rid)


def _logged(path: Path, recording_id: str) -> Path:
    """A small recording with a blueprint, written under ``recording_id``."""
    t = np.arange(30) / 100.0
    points = np.random.default_rng(1).normal(size=(30, 4, 3))
    try:
        rrlog.set_run(recording_id)
        with rrlog.recording(path, blueprint=rrlog.trial_blueprint()) as rec:
            rrlog.log_trial(rec, "fpca/s01/t02/r1", 0.0, t, markers_mm={"arm": points},
                            series={"joints": (points[:, 0], ["a", "b", "c"])})
    finally:
        rrlog.set_run(None)
    return path


def _chunks(path: Path) -> tuple[list[str], int]:
    """Chunk ids of a file's recording store, in order, and the number of its blueprint's chunks."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    (blueprint,) = reader.blueprints()
    return [c.id for c in reader.stream()], sum(1 for _ in reader.stream(store=blueprint))


def test_run_recording_id_names_the_run_s_outputs_and_rerun_settings() -> None:
    rid = rrlog.run_recording_id({"calibrate": "k1", "fpca": "k2"}, {"trials": "sample", "sample_size": 4})
    assert rid == rrlog.run_recording_id({"fpca": "k2", "calibrate": "k1"}, {"sample_size": 4, "trials": "sample"})
    assert rid != rrlog.run_recording_id({"calibrate": "k1", "fpca": "k3"}, {"trials": "sample", "sample_size": 4})
    assert rid != rrlog.run_recording_id({"calibrate": "k1", "fpca": "k2"}, {"trials": "all", "sample_size": 4})
    assert rid != rrlog.run_recording_id({"calibrate": "k1"}, {"trials": "sample", "sample_size": 4})


def test_restamp_keeps_every_chunk_and_the_blueprint_under_the_new_ids(tmp_path: Path) -> None:
    source = _logged(tmp_path / "a.rrd", "old-run")
    before = source.read_bytes()
    copy = rrlog.restamp(source, tmp_path / "out" / "a.rrd", "new-run")
    assert rrlog.recording_stamp(source) == (rrlog.APPLICATION_ID, "old-run")
    assert rrlog.recording_stamp(copy) == (rrlog.APPLICATION_ID, "new-run")
    from rerun.chunk import RrdReader

    assert RrdReader(str(copy)).blueprints()[0].application_id == rrlog.APPLICATION_ID
    assert _chunks(copy) == _chunks(source) and _chunks(source)[1] > 0  # same chunks in order, blueprint kept
    assert rrlog.recording_entities(copy) == rrlog.recording_entities(source)
    assert source.read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.rrd"]  # no temporary left
    rerun_cli = Path(sys.executable).parent / "rerun"
    if rerun_cli.exists():
        done = subprocess.run([str(rerun_cli), "rrd", "verify", str(copy)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]


def test_link_recording_links_a_file_of_the_run_and_stamps_another_once(tmp_path: Path) -> None:
    ours = _logged(tmp_path / "cache" / "ours.rrd", "this-run")
    theirs = _logged(tmp_path / "cache" / "theirs.rrd", "other-run")
    theirs_bytes = theirs.read_bytes()
    run_a, run_b = tmp_path / "run-a", tmp_path / "run-b"
    run_a.mkdir(), run_b.mkdir()
    try:
        rrlog.set_run("this-run")
        rrlog.link_recording(ours, run_a / "ours.rrd")
        rrlog.link_recording(theirs, run_a / "theirs.rrd")
        rrlog.link_recording(theirs, run_b / "theirs.rrd")  # a later run of the same settings
    finally:
        rrlog.set_run(None)
    assert (run_a / "ours.rrd").stat().st_ino == ours.stat().st_ino  # already the run's: linked, not rewritten
    assert rrlog.recording_stamp(run_a / "theirs.rrd") == (rrlog.APPLICATION_ID, "this-run")
    stamped = tmp_path / "cache" / rrlog.STAMPED_DIR / "this-run" / "theirs.rrd"
    assert {(run_a / "theirs.rrd").stat().st_ino, (run_b / "theirs.rrd").stat().st_ino} == {stamped.stat().st_ino}
    assert theirs.read_bytes() == theirs_bytes and rrlog.recording_stamp(theirs) == (rrlog.APPLICATION_ID, "other-run")
    assert _chunks(run_b / "theirs.rrd") == _chunks(theirs)


def test_link_recording_outside_a_run_or_of_an_unreadable_file_links_it_as_it_is(tmp_path: Path, caplog) -> None:
    theirs = _logged(tmp_path / "theirs.rrd", "other-run")
    rrlog.link_recording(theirs, tmp_path / "linked.rrd")  # no run set
    assert (tmp_path / "linked.rrd").stat().st_ino == theirs.stat().st_ino
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(b"not a recording")
    try:
        rrlog.set_run("this-run")
        rrlog.link_recording(broken, tmp_path / "broken-linked.rrd")
    finally:
        rrlog.set_run(None)
    assert (tmp_path / "broken-linked.rrd").read_bytes() == b"not a recording"
    assert "broken.rrd cannot be read back" in caplog.text


def _inside_view(points: np.ndarray, position: np.ndarray, target: np.ndarray, fov_deg: float) -> np.ndarray:
    """Whether each point lies in the cone of full angle ``fov_deg`` from ``position`` towards ``target``."""
    axis = (target - position) / np.linalg.norm(target - position)
    rays = points - position
    cos = rays @ axis / np.linalg.norm(rays, axis=1)
    return cos >= np.cos(np.radians(fov_deg) / 2)


def test_framing_eye_keeps_every_point_in_view_from_in_front_and_above() -> None:
    rng = np.random.default_rng(2)
    # Six arms 700 mm apart along x, as the evaluate recording lays them out, and a NaN (occluded) point.
    points = rng.normal(scale=150.0, size=(6, 40, 4, 3)) + (np.arange(6) * 700.0)[:, None, None, None] * [1, 0, 0]
    points[0, 0, 0] = np.nan
    position, target = rrlog.framing_eye(points)
    finite = points.reshape(-1, 3)[np.isfinite(points.reshape(-1, 3)).all(axis=1)]
    assert _inside_view(finite, position, target, rrlog.FRAMING_FOV_DEG).all()
    assert position[1] < target[1] and position[2] > target[2]  # in front (-y) and above (z up)
    near = target + 0.5 * (position - target)  # half as far: the outer arms leave the view
    assert not _inside_view(finite, near, target, rrlog.FRAMING_FOV_DEG).all()
    with pytest.raises(ValueError, match="no finite point"):
        rrlog.framing_eye(np.full((3, 3), np.nan))


def test_palette_gives_each_method_and_joint_its_own_colour() -> None:
    from pipeline.config.evaluate import HUMAN, METHODS
    from pipeline.core.vocabulary.columns import JOINT_COLUMNS

    methods = [HUMAN, *METHODS]
    assert len({rrlog.method_color(m) for m in methods}) == len(methods)
    assert len({rrlog.method_color(v) for v in ("penalty", "exact", "free")}) == 3
    assert rrlog.method_color("some_new_method") == rrlog.OTHER_COLOR not in {rrlog.method_color(m) for m in methods}
    assert [rrlog.series_color(q) for q in JOINT_COLUMNS] == [rrlog.JOINT_COLORS[q] for q in JOINT_COLUMNS]
    assert len(set(rrlog.JOINT_COLORS.values())) == len(JOINT_COLUMNS)
    legend = rrlog.legend_markdown("Methods", {"fpca_map": rrlog.method_color("fpca_map")}, {"fpca_map": "arm 2"})
    assert "| fpca_map | #d62728 | 214, 39, 40 | arm 2 |" in legend


def test_trial_recording_keeps_units_apart_and_opens_on_the_first_trial(tmp_path: Path) -> None:
    path = tmp_path / "trials.rrd"
    t = np.arange(40) / 100.0 + 0.5
    rng = np.random.default_rng(3)
    points = rng.normal(scale=100.0, size=(40, 4, 3))
    trials = ["identify/s01/t01/r1", "identify/s02/t03/r1"]
    panels = {"joint angles (rad)": "joints", "innovation RMS (mm)": "innovation_mm"}
    blueprint = rrlog.trial_blueprint("identify", trials=trials, panels=panels, first_span_s=(t[0], t[-1]),
                                      scene_mm=points)
    with rrlog.recording(path, "test", blueprint=blueprint) as rec:
        offset = 0.0
        for entity in trials:
            offset = rrlog.log_trial(rec, entity, offset, t, markers_mm={"arm": points},
                                     skeleton_mm={"skeleton": points},
                                     series={"joints": (rng.normal(size=(40, 7)), [f"q{i}" for i in range(1, 8)]),
                                             "innovation_mm": (rng.normal(size=(40, 1)), ["rms"])})
    bp = rrlog.stored_components(path, "blueprint")
    views = {v["ViewBlueprint:display_name"][0]: bp[f"{e}/ViewContents"]["ViewContents:query"]
             for e, v in bp.items() if "ViewBlueprint:display_name" in v}
    assert views["joint angles (rad)"] == [f"+ /{e}/joints/**" for e in trials]
    assert views["innovation RMS (mm)"] == [f"+ /{e}/innovation_mm/**" for e in trials]
    assert views["markers and skeleton (mm)"] == ["$origin/**"]
    panel = bp["/time_panel"]
    assert panel["TimePanelBlueprint:timeline"] == ["time"]
    assert panel["TimePanelBlueprint:time_selection"] == [{"min": 500_000_000, "max": 890_000_000}]
    from rerun.blueprint.components import LoopMode, PlayState

    assert panel["TimePanelBlueprint:loop_mode"] == [LoopMode.Selection.value]
    assert panel["TimePanelBlueprint:play_state"] == [PlayState.Playing.value]
    (eye,) = [v for e, v in bp.items() if e.endswith("/EyeControls3D")]
    position, target = np.array(eye["EyeControls3D:position"][0]), np.array(eye["EyeControls3D:look_target"][0])
    assert _inside_view(points.reshape(-1, 3), position, target, rrlog.FRAMING_FOV_DEG).all()
    static = rrlog.stored_components(path)
    for e in trials:  # one colour per joint, the same in every trial
        colors = [rrlog.unpack_rgb(static[f"/{e}/joints/q{i}"]["SeriesLines:colors"][0]) for i in range(1, 8)]
        assert colors == [rrlog.JOINT_COLORS[f"q{i}"] for i in range(1, 8)]
        assert static[f"/{e}/skeleton"]["LineStrips3D:labels"] == ["skeleton"]


class _SlowWriter:
    """A stream whose flush times out ``n_slow`` times while its file grows (or, with ``grow`` False, never ends)."""

    def __init__(self, path: Path, n_slow: int, grow: bool) -> None:
        self.path, self.n_slow, self.grow, self.calls = path, n_slow, grow, 0

    def flush(self, timeout_sec: float) -> None:
        self.calls += 1
        if self.grow and self.calls > self.n_slow:
            return
        if self.grow:
            with self.path.open("ab") as f:
                f.write(b"x" * 10)
        raise RuntimeError("flush timed out")


def test_a_flush_waits_while_its_file_grows_and_gives_up_on_a_stopped_writer(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(rrlog, "FLUSH_STALL_S", 0.05)
    path = tmp_path / "x.rrd"
    path.write_bytes(b"")
    growing = _SlowWriter(path, n_slow=30, grow=True)  # longer than the stall window in all, but never idle
    monkeypatch.setattr(rrlog, "time", SimpleNamespace(monotonic=_ticking_clock(0.01)))  # this module's clock only
    rrlog._flush(growing, path)  # type: ignore[arg-type]
    assert growing.calls == 31
    stuck = _SlowWriter(path, n_slow=0, grow=False)
    with pytest.raises(rrlog.RecordingWriterStopped, match=r"stopped \(300 bytes written, none for 0 s\)"):
        rrlog._flush(stuck, path)  # type: ignore[arg-type]
    assert stuck.calls == 5


def _ticking_clock(step_s: float):
    now = [0.0]

    def monotonic() -> float:
        now[0] += step_s
        return now[0]

    return monotonic


def test_a_recording_whose_writer_fails_is_one_error_naming_it_and_nothing_is_left(tmp_path: Path) -> None:
    """A real write error other than a full disk (EFBIG: the process's file size limit) while saving."""
    script = (
        "import resource, signal, sys\n"
        "import numpy as np\n"
        "from pipeline.core.runs import rrlog\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))\n"
        "try:\n"
        f"    with rrlog.recording({str(tmp_path / 'x.rrd')!r}) as rec:\n"
        "        t = np.arange(2000) / 100.0\n"
        "        rrlog.log_point_series(rec, 'p', t, np.random.default_rng(0).normal(size=(2000, 20, 3)))\n"
        "except rrlog.RecordingWriterStopped as exc:\n"
        "    print('stopped:', exc)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"stopped: {tmp_path / 'x.rrd'}: not written: the recording's file writer stopped" in done.stdout
    assert list(tmp_path.iterdir()) == []  # no partial .rrd, no temporary
