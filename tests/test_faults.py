"""The cache after something went wrong: damaged bytes, forced repairs, deleted manifests, failed subjects.

Each case damages a copy of computed outputs (calibrate, identify and normalize
of the tiny dataset) the way a disk, a crash or a hand could, then runs the
pipeline as a user would, and checks that the damage is found, reported and
repaired by the pipeline itself; ``python -m pipeline.runs verify`` and ``gc``
are run on a damaged and a stale store.
"""

from __future__ import annotations

import logging
import pickle
import shutil
import socket
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.core.artifacts.calibration import CALIBRATION_FILE
from pipeline.core.artifacts.joints import JOINTS_DIR
from pipeline.core.artifacts.manifest import manifest_path
from pipeline.core.artifacts.normalized import NORMALIZED_FILE
from pipeline.core.io.files import write_json
from pipeline.core.runs.rrlog import STAMPED_DIR
from pipeline.core.runs.store import PARTIAL_PREFIX, StageOutput
from pipeline.core.subjects.skeleton import SubjectFailure
from pipeline.core.vocabulary.errors import DataError
from pipeline.runs.__main__ import main as runs_main
from testkit.faults import flip_bytes, sha256
from testkit.identify_helpers import overrides_with
from testkit.pipeline_helpers import run_stage

pytestmark = pytest.mark.slow  # each case runs one to three stages


@pytest.fixture(scope="module")
def computed(tiny_dataset, tmp_path_factory):
    """calibrate, identify and normalize of the tiny dataset; returns (overrides, run context)."""
    root = tmp_path_factory.mktemp("faults")
    overrides = [*overrides_with(tiny_dataset.overrides, processed=root / "processed"), "rerun=off"]
    for stage in ("calibrate", "identify", "normalize"):
        _, ctx = run_stage(stage, overrides, root / f"run-{stage}")
    return overrides, ctx


def _copy(computed, tmp_path: Path):
    """A copy of the computed outputs to damage: (overrides reading it, folder of each stage's output)."""
    overrides, ctx = computed
    processed = tmp_path / "processed"
    shutil.copytree(ctx.processed_dir, processed / ctx.processed_dir.name, symlinks=True)
    folders = {stage: processed / ctx.processed_dir.name / stage / ctx.stage_dir(stage).name
               for stage in ("calibrate", "identify", "normalize")}
    return overrides_with(overrides, processed=processed), folders


def test_flipped_bytes_in_a_cached_output_are_reported_and_recomputed(computed, tmp_path, caplog) -> None:
    overrides, folders = _copy(computed, tmp_path)
    path = folders["normalize"] / NORMALIZED_FILE
    original = sha256(path)
    flip_bytes(path, 16)
    assert pq.ParquetFile(path).metadata.num_rows > 0  # the footer still reads: only the bytes tell
    caplog.set_level(logging.WARNING, logger="pipeline.runner")
    run_stage("normalize", overrides, tmp_path / "run")
    assert "is damaged" in caplog.text and f"{path}: checksum xxh3_128:" in caplog.text and "found" in caplog.text
    assert sha256(path) == original


@pytest.mark.parametrize("force", ["cache.force=[normalize]", "cache.enabled=false"])
def test_a_forced_run_replaces_the_damaged_output(computed, tmp_path, force) -> None:
    overrides, folders = _copy(computed, tmp_path)
    path = folders["normalize"] / NORMALIZED_FILE
    original = sha256(path)
    flip_bytes(path, 16)
    assert sha256(path) != original
    run_stage("normalize", [*overrides, force], tmp_path / "run")
    assert sha256(path) == original
    assert sorted(p.name for p in folders["normalize"].parent.iterdir() if p.name.startswith(".")) == []


def test_a_deleted_manifest_makes_the_output_recomputed(computed, tmp_path, caplog) -> None:
    overrides, folders = _copy(computed, tmp_path)
    manifest = manifest_path(folders["normalize"] / NORMALIZED_FILE)
    text = manifest.read_text()
    manifest.unlink()
    caplog.set_level(logging.INFO, logger="pipeline.runner")
    run_stage("normalize", overrides, tmp_path / "run")
    assert f"{manifest}: missing" in caplog.text and "stage normalize: cached" not in caplog.text
    assert manifest.read_text() == text


def test_a_flipped_bit_in_an_upstream_partition_stops_the_reader_until_its_stage_recomputes_it(
        computed, tmp_path) -> None:
    overrides, folders = _copy(computed, tmp_path)
    partition = folders["identify"] / JOINTS_DIR / "subject-02.parquet"
    original = sha256(partition)
    data = bytearray(partition.read_bytes())
    data[len(data) // 2] ^= 0x04  # one bit
    partition.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"subject-02\.parquet: checksum .*found .*\+stage=identify"):
        run_stage("normalize", [*overrides, "cache.force=[normalize]"], tmp_path / "run-1")
    run_stage("identify", overrides, tmp_path / "run-2")  # finds its cached output damaged, recomputes it
    assert sha256(partition) == original
    run_stage("normalize", [*overrides, "cache.force=[normalize]"], tmp_path / "run-3")


def _partial(folders: dict[str, Path], tiny_dataset) -> tuple[Path, dict[str, str]]:
    """The calibrate output removed, and its ``.partial-<key>/`` folder with the inputs it would be made from."""
    calibrate = folders["calibrate"]
    shutil.rmtree(calibrate)
    raw = tiny_dataset.raw_dir
    synth = StageOutput(raw.parent.parent, "synth", raw.name, {}, home=raw.parent)
    partial = calibrate.with_name(f"{PARTIAL_PREFIX}{calibrate.name}")
    partial.mkdir()
    return partial, {"synth": synth.fingerprint()}


def test_a_subject_that_failed_is_tried_again_not_resumed_as_failed(computed, tmp_path, tiny_dataset) -> None:
    overrides, folders = _copy(computed, tmp_path)
    partial, inputs = _partial(folders, tiny_dataset)
    write_json({"inputs": inputs}, partial / "inputs.json")
    # What a run whose raw data could not be read left: subject 2 "done", as a failure.
    (partial / "subject-02.pickle").write_bytes(
        pickle.dumps(SubjectFailure(2, "cannot read the subject's markers: damaged file")))
    run_stage("calibrate", overrides, tmp_path / "run")
    calibrated = pq.read_table(folders["calibrate"] / CALIBRATION_FILE).column("subject").to_pylist()
    assert sorted(calibrated) == [1, 2]
    assert not partial.exists()


def test_a_partial_made_from_other_upstream_data_is_discarded(computed, tmp_path, tiny_dataset, caplog) -> None:
    overrides, folders = _copy(computed, tmp_path)
    partial, inputs = _partial(folders, tiny_dataset)
    write_json({"inputs": {"synth": "0123456789abcdef"}}, partial / "inputs.json")  # a raw dataset since regenerated
    (partial / "subject-01.pickle").write_bytes(pickle.dumps("a result computed from the old data"))
    caplog.set_level(logging.INFO)
    run_stage("calibrate", overrides, tmp_path / "run")
    assert "discarded the per-subject results" in caplog.text and "already done" not in caplog.text
    calibrated = pq.read_table(folders["calibrate"] / CALIBRATION_FILE).column("subject").to_pylist()
    assert sorted(calibrated) == [1, 2]


def test_verify_lists_the_damaged_output_and_gc_what_nothing_refers_to(computed, tmp_path, capsys) -> None:
    _, folders = _copy(computed, tmp_path)
    processed = folders["normalize"].parents[2]
    assert runs_main(["verify", str(processed)]) == 0
    damaged = folders["normalize"] / NORMALIZED_FILE
    original = damaged.read_bytes()
    flip_bytes(damaged, 1)
    capsys.readouterr()
    assert runs_main(["verify", str(processed)]) == 1
    out = capsys.readouterr().out
    assert f"DAMAGED {folders['normalize']}" in out and f"{damaged}: checksum" in out and "1 damaged" in out
    damaged.write_bytes(original)

    stale = folders["normalize"].with_name("0123456789ab")  # an output of other settings, no alias to it
    shutil.copytree(folders["normalize"], stale)
    stamped = folders["identify"] / "run" / STAMPED_DIR / "rid"
    stamped.mkdir(parents=True)
    (stamped / "identify.rrd").write_bytes(b"x" * 1000)
    host = socket.gethostname().replace("-", "_")
    dead = folders["identify"].parent / f".tmp-{host}-{2**22 + 12345}-abcd1234-{folders['identify'].name}"
    dead.mkdir()
    partial = folders["calibrate"].with_name(f"{PARTIAL_PREFIX}{folders['calibrate'].name}")
    partial.mkdir()
    (partial / "subject-01.pickle").write_bytes(b"y" * 10)
    runs = tmp_path / "no-runs"
    capsys.readouterr()
    assert runs_main(["gc", str(processed), "--runs", str(runs)]) == 0
    listed = capsys.readouterr().out
    for kind, path in (("unreferenced output", stale), ("stamped copies", stamped.parent),
                       ("dead temporary", dead), ("partial results", partial)):
        assert any(kind in line and line.endswith(str(path)) for line in listed.splitlines()), (kind, listed)
    assert all(str(folders[s]) + "\n" not in listed for s in folders)  # each has its alias
    assert stale.exists() and "--yes" in listed
    assert runs_main(["gc", str(processed), "--runs", str(runs), "--yes"]) == 0
    assert "freed" in capsys.readouterr().out
    assert not any(p.exists() for p in (stale, stamped.parent, dead, partial))
    assert all(folders[s].is_dir() for s in folders)
    assert runs_main(["gc", str(processed), "--runs", str(runs)]) == 0
    assert "nothing to remove" in capsys.readouterr().out
