"""Faults at run time, each reproduced through the real pipeline: a cut C3D read through ezc3d, the main
process killed alone during a parallel stage, a full disk, a trial without its trunk reference, plan
settings that cannot be planned, and a run that records nothing reusing cached recordings."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from pipeline.core.vocabulary.errors import DataError
from pipeline.stages.synth.formats import C3D_DEC, read_c3d, read_recording, write_c3d
from testkit.c3d_files import to_integer, to_processor
from testkit.faults import children_once_up, survivors_of_killing
from testkit.pipeline_helpers import REPO, data_overrides

NAMES = ("RSHO1", "RUAR1", "RHAN1")


def _markers(n_frames: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    base = np.array([[150.0, -280.0, 1350.0], [180.0, -150.0, 1100.0], [300.0, 200.0, 900.0]])
    return base + rng.normal(0.0, 30.0, (n_frames, len(NAMES), 3))


def _cut(data: bytes, frames_kept: int, frame_bytes: int, big_endian: bool = False) -> bytes:
    """``data`` cut inside the point data, a few bytes into frame ``frames_kept + 1``."""
    start = (int(np.frombuffer(data, ">u2" if big_endian else "<u2", 1, 16)[0]) - 1) * 512
    return data[: start + frames_kept * frame_bytes + 5]


# --- a cut C3D on the ezc3d path ---------------------------------------------------------------------------


def _kinds(tmp_path: Path) -> dict[str, tuple[bytes, int, int]]:
    """C3D files that the direct reader hands to ezc3d: (bytes, frames declared, bytes per frame)."""
    write_c3d(tmp_path / "float.c3d", 100.0, NAMES, _markers(400))
    intel = (tmp_path / "float.c3d").read_bytes()
    disagreeing = bytearray(intel)
    disagreeing[8:10] = np.uint16(350).tobytes()  # header frames 1-350, POINT:FRAMES 400 (what ezc3d reads)
    write_c3d(tmp_path / "long.c3d", 100.0, NAMES, _markers(66_000))
    return {
        "integer": (to_integer(intel), 400, 3 * 4 * 2),
        "dec": (to_processor(intel, C3D_DEC), 400, 3 * 4 * 4),
        "dec-integer": (to_processor(to_integer(intel), C3D_DEC), 400, 3 * 4 * 2),
        "header-disagrees": (bytes(disagreeing), 400, 3 * 4 * 4),
        "65535-frames": ((tmp_path / "long.c3d").read_bytes(), 65_535, 3 * 4 * 4),
    }


@pytest.mark.parametrize("kind", ["integer", "dec", "dec-integer", "header-disagrees", "65535-frames"])
def test_a_cut_c3d_read_through_ezc3d_is_an_error_naming_the_counts(tmp_path: Path, kind: str) -> None:
    data, declared, frame_bytes = _kinds(tmp_path)[kind]
    whole, cut = tmp_path / f"{kind}.c3d", tmp_path / f"{kind}-cut.c3d"
    whole.write_bytes(data)
    if kind != "65535-frames":  # ezc3d writes that one with more frames than it declares (below)
        assert read_c3d(whole).markers_mm.shape[0] == declared
    kept = declared - 100
    cut.write_bytes(_cut(data, kept, frame_bytes))
    with pytest.raises(DataError, match=rf"{kind}-cut\.c3d: the point data end after frame {kept} of {declared} "
                                        rf"\(header frames .*POINT:FRAMES .*{kept} read; the file is truncated\?\)"):
        read_recording(cut)


def test_a_c3d_of_more_than_65535_frames_without_their_count_is_refused(tmp_path: Path) -> None:
    """ezc3d writes 66000 frames under a header and POINT:FRAMES of 65535, and reads back 65535."""
    write_c3d(tmp_path / "long.c3d", 100.0, NAMES, _markers(66_000))
    with pytest.raises(DataError, match=r"long\.c3d: the point data hold more frames than the header and "
                                        r"POINT:FRAMES declare .*65535 read\): a recording of more than 65535"):
        read_recording(tmp_path / "long.c3d")


# --- nothing left running when the main process is killed alone --------------------------------------------


@pytest.mark.slow
def test_killing_only_the_main_process_ends_its_workers(tmp_path: Path) -> None:
    """SIGKILL to the run's pid alone (not its group) during synth's parallel generation: its loky workers and
    resource tracker end too."""
    overrides = [o for o in data_overrides(tmp_path) if o != "compute.n_jobs=1"]
    command = [sys.executable, "-m", "pipeline", "+stage=synth", *overrides, "dataset.subjects=8", "compute.n_jobs=2",
               "rerun=off", f"hydra.run.dir={tmp_path / 'run'}"]
    run = subprocess.Popen(command, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        children = children_once_up(run, 120.0)
        assert children, "no worker process started"
        left = [(p.pid, " ".join(p.cmdline())[:120]) for p in survivors_of_killing(run, children)]
        assert not left, left
    finally:
        for p in psutil.Process(os.getpid()).children(recursive=True):  # only what this test started
            if p.pid == run.pid:
                p.kill()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(run.pid, signal.SIGKILL)  # the group this test made for the run, if anything is left


@pytest.mark.slow
def test_killing_only_a_sweeps_main_process_ends_the_launchers_workers(tmp_path: Path) -> None:
    """SIGKILL to a ``-m`` sweep's pid alone while its two jobs run in the joblib launcher's workers: they end too."""
    command = [sys.executable, "-m", "pipeline", "-m", "+stage=synth", *data_overrides(tmp_path), "dataset.subjects=8",
               "dataset.seed=1,2", "rerun=off", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    run = subprocess.Popen(command, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 180.0
        while len(list((tmp_path / "sweep").glob("*/.hydra"))) < 2 and time.monotonic() < deadline:
            assert run.poll() is None, "the sweep ended before its jobs started"
            time.sleep(0.2)
        time.sleep(2.0)  # each job past its start
        children = psutil.Process(run.pid).children(recursive=True)
        assert len(children) >= 2, children
        left = [(p.pid, " ".join(p.cmdline())[:120]) for p in survivors_of_killing(run, children)]
        assert not left, left
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(run.pid, signal.SIGKILL)  # the group this test made for the sweep, if anything is left


# --- a full disk --------------------------------------------------------------------------------------------


@pytest.fixture
def small_tmpfs(tmp_path: Path):
    """A 256 KiB tmpfs mounted for the test (root only; skipped where mounting is not allowed)."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.decode(errors='replace').strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_a_recording_on_a_full_disk_is_one_error_naming_it_and_nothing_is_left(small_tmpfs: Path) -> None:
    """On a real full file system the Rerun writer stops (a Rust error in a log line, and its flush waited for
    ever): in a child process, so a hang fails the test instead of holding it up."""
    script = (
        "import numpy as np\n"
        "from pipeline.core.runs import rrlog\n"
        "from pipeline.core.vocabulary.errors import DiskFullError\n"
        "try:\n"
        f"    with rrlog.recording({str(small_tmpfs / 'x.rrd')!r}) as rec:\n"
        "        rrlog.log_point_series(rec, 'p', np.arange(20000) / 100,\n"
        "                               np.random.default_rng(0).normal(size=(20000, 5, 3)))\n"
        "except DiskFullError as exc:\n"
        "    print(exc)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().startswith(f"{small_tmpfs / 'x.rrd'}: no space left on device (ENOSPC)"), done.stdout
    assert list(small_tmpfs.iterdir()) == []  # neither the recording nor its temporary


def test_parquet_on_a_full_disk_is_one_error_naming_it(small_tmpfs: Path) -> None:
    import pyarrow as pa

    from pipeline.core.io.files import write_table
    from pipeline.core.vocabulary.errors import DiskFullError

    table = pa.table({"x": np.random.default_rng(1).normal(size=200_000)})
    with pytest.raises(DiskFullError, match=r"t\.parquet: no space left on device \(ENOSPC\)"):
        write_table(table, small_tmpfs / "t.parquet")
    assert list(small_tmpfs.iterdir()) == []


def _fill(folder: Path) -> None:
    """Write one file into ``folder`` until its file system is full."""
    with contextlib.suppress(OSError), open(folder / "filler", "wb", buffering=0) as handle:
        while True:
            handle.write(b"\0" * 4096)


@pytest.mark.slow
def test_run_files_copied_onto_a_full_disk_are_one_error_naming_the_file(tiny_dataset, tmp_path, small_tmpfs) -> None:
    """The run folder on a full file system, the outputs elsewhere: the stage's recording, copied into the run
    folder (not through an atomic write), ends the run in one DiskFullError naming the copy, not an OSError."""
    from pipeline.core.vocabulary.errors import DiskFullError
    from testkit.identify_helpers import overrides_with
    from testkit.pipeline_helpers import run_stage

    overrides = overrides_with(tiny_dataset.overrides, processed=tmp_path / "processed")
    (small_tmpfs / "run").mkdir()
    _fill(small_tmpfs)
    with pytest.raises(DiskFullError, match=rf"^{small_tmpfs / 'run'}/calibrate\.rrd: no space left on device"):
        run_stage("calibrate", overrides, small_tmpfs / "run")


# --- a trial without its trunk reference --------------------------------------------------------------------


@pytest.mark.slow
def test_a_trial_whose_trunk_marker_is_missing_throughout_is_rejected_with_the_reason(tiny_dataset, tmp_path) -> None:
    """One chest-plate marker gone from every frame of one trial: calibrate leaves the trial out and lists it,
    identify rejects it naming the marker; the subject's other trials are identified as before."""
    from pipeline.core.artifacts.joints import JOINTS_DIR, TRIALS_FILE
    from pipeline.core.artifacts.rejections import rejected_file
    from pipeline.core.io.files import read_table
    from testkit.identify_helpers import copy_raw, damage, overrides_with
    from testkit.pipeline_helpers import run_stage

    raw = copy_raw(tiny_dataset.raw_dir, tmp_path)
    damage(raw, [((1, 6, 1), ["chest_1"], slice(0, None), None)])
    overrides = overrides_with(tiny_dataset.overrides, raw=tmp_path / "raw", processed=tmp_path / "processed")
    overrides += ["rerun=off"]
    _, calibrated = run_stage("calibrate", overrides, tmp_path / "run-c")
    left_out = read_table(calibrated.stage_dir("calibrate") / rejected_file("calibrate")).to_pylist()
    assert [(r["key"], r["reason"][:60]) for r in left_out] == [
        ("s01/t06/r1", "trunk reference marker(s) ['chest_1'] missing in every frame")]
    _, ctx = run_stage("identify", overrides, tmp_path / "run-i")
    rejected = read_table(ctx.stage_dir("identify") / rejected_file("identify")).to_pylist()
    assert [r["key"] for r in rejected] == ["s01/t06/r1"]
    assert rejected[0]["reason"].startswith("trunk reference marker(s) ['chest_1'] missing in every frame")
    trials = read_table(ctx.stage_dir("identify") / TRIALS_FILE).to_pandas()
    assert trials["accepted"].sum() == len(trials) - 1
    joints = read_table(ctx.stage_dir("identify") / JOINTS_DIR).to_pandas()
    assert not ((joints.subject == 1) & (joints.task == 6) & (joints.rep == 1)).any()


# --- plan settings that cannot be planned ------------------------------------------------------------------


def test_a_basis_smaller_than_smax_is_refused_before_any_stage_runs(tmp_path: Path) -> None:
    """fpca.n_components=3 below plan.smax=4 failed two thirds of the plan scenarios and exited 0."""
    done = subprocess.run([sys.executable, "-m", "pipeline", "+stage=all", *data_overrides(tmp_path),
                           "fpca.n_components=3", "plan.smax=4", f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    last = (done.stdout + done.stderr).strip().splitlines()[-1]
    assert "plan.smax=4 exceeds fpca.n_components=3" in last, last
    assert not (tmp_path / "raw").exists()  # refused at start-up: synth did not run


# --- a run that records nothing reuses cached recordings -----------------------------------------------------


def test_a_run_without_recordings_writes_nothing_into_the_cached_folders(tiny_dataset, tmp_path) -> None:
    """rerun=off reusing a calibrate output recorded by a run of other settings: its recording is linked as it is,
    no stamped copy is written beside it."""
    from pipeline.core.runs import rrlog
    from testkit.identify_helpers import overrides_with
    from testkit.pipeline_helpers import run_stage

    overrides = overrides_with(tiny_dataset.overrides, processed=tmp_path / "processed")
    _, recorded = run_stage("calibrate", overrides, tmp_path / "run-recorded")
    cached = recorded.stage_dir("calibrate")
    before = sorted(p.relative_to(cached) for p in cached.rglob("*"))
    _, off = run_stage("calibrate", [*overrides, "rerun=off"], tmp_path / "run-off")
    assert off.stage_dir("calibrate") == cached  # the same output, reused
    assert not list((tmp_path / "processed").rglob(rrlog.STAMPED_DIR))
    assert sorted(p.relative_to(cached) for p in cached.rglob("*")) == before
    linked = list((tmp_path / "run-off").rglob("*.rrd"))
    assert linked and all(p.stat().st_nlink > 1 for p in linked)  # hard links of the cached files, not copies


UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"


@pytest.mark.slow
@pytest.mark.skipif(not UE_ADL.exists(), reason="shared/data/ue_adl not present")
def test_a_recorded_trial_without_its_sternum_marker_is_rejected(tmp_path: Path) -> None:
    """The UE-ADL set's trunk frame (sternum and acromion clusters, not rigid): the sternum gone from every frame
    of one trial turned its angles by degrees, with no warning; now the trial is rejected, naming STRN."""
    from pipeline.core.artifacts.rejections import rejected_file
    from pipeline.core.io.files import read_table
    from testkit.identify_helpers import copy_raw, damage, overrides_with
    from testkit.pipeline_helpers import run_stage

    overrides = data_overrides(tmp_path, name="rec") + [
        "dataset=ue_adl", "dataset.name=rec", "dataset.subjects=[2]", "dataset.tasks=[9,12]", "dataset.reps=2",
        "rerun=off"]
    _, synth = run_stage("synth", overrides, tmp_path / "run-synth")
    damaged = tmp_path / "damaged"
    raw = copy_raw(synth.raw_dir, damaged, name="rec")
    damage(raw, [((2, 9, 1), ["STRN"], slice(0, None), None)])
    overrides = overrides_with(overrides, raw=damaged / "raw", processed=damaged / "processed")
    run_stage("calibrate", overrides, tmp_path / "run-calibrate")
    _, ctx = run_stage("identify", overrides, tmp_path / "run-identify")
    rejected = read_table(ctx.stage_dir("identify") / rejected_file("identify")).to_pylist()
    assert [r["key"] for r in rejected] == ["s02/t09/r1"], rejected
    assert rejected[0]["reason"].startswith("trunk reference marker(s) ['STRN'] missing in every frame")
