"""The store as a whole: every output verified, and what no alias, run or kept output refers to."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from pipeline.core.io.files import write_json
from pipeline.core.runs.housekeeping import freed_bytes, garbage, key_folders, remove, verify
from pipeline.core.runs.store import StageOutput, point_alias


def _write(root: Path, stage: str, key: str, inputs: dict[str, str] | None = None, size: int = 100) -> StageOutput:
    out = StageOutput(root, stage, key, {"inputs": inputs or {}})
    with out.writing() as tmp:
        (tmp / "data.bin").write_bytes(b"d" * size)
    return out


def test_verify_reports_only_the_damaged_and_the_incomplete(tmp_path: Path) -> None:
    good = _write(tmp_path, "fpca", "aaaaaaaaaaaa")
    bad = _write(tmp_path, "fpca", "bbbbbbbbbbbb")
    (bad.folder / "data.bin").write_bytes(b"D" + b"d" * 99)
    incomplete = tmp_path / "plan" / "cccccccccccc"
    incomplete.mkdir(parents=True)
    point_alias(good, "all")  # an alias is not an output of its own
    assert [p.name for p in key_folders(tmp_path)] == ["aaaaaaaaaaaa", "bbbbbbbbbbbb", "cccccccccccc"]
    damaged = verify([tmp_path])
    assert sorted(damaged) == [bad.folder, incomplete]
    assert "data.bin: checksum" in damaged[bad.folder][0] and "incomplete" in damaged[incomplete][0]


def test_gc_keeps_what_an_alias_a_run_or_a_kept_output_refers_to(tmp_path: Path) -> None:
    store, runs = tmp_path / "processed", tmp_path / "outputs"
    normalize_old = _write(store, "normalize", "000000000001")
    normalize = _write(store, "normalize", "000000000002")
    fpca = _write(store, "fpca", "000000000003", inputs={"normalize": normalize.key})
    by_run = _write(store, "fpca", "000000000004", size=300)
    stale = _write(store, "fpca", "000000000005", size=500)
    point_alias(fpca, "all")  # keeps fpca, and the normalize output it was computed from
    point_alias(normalize_old, "all")
    write_json({"fpca": {"key": by_run.key, "folder": str(by_run.folder)}}, runs / "r1" / "outputs.json")
    stamped = fpca.folder / "run" / ".stamped" / "rid"
    stamped.mkdir(parents=True)
    (stamped / "fpca.rrd").write_bytes(b"s" * 40)
    host = socket.gethostname().replace("-", "_")
    dead = store / "fpca" / f".tmp-{host}-{2**22 + 7}-0badf00d-000000000006"
    live = store / "fpca" / f".tmp-{host}-{os.getpid()}-0badf00d-000000000007"
    dead.mkdir()
    live.mkdir()
    partial = store / "fpca" / ".partial-000000000008"
    partial.mkdir()
    found = garbage([store], [runs])
    assert {(g.kind, g.path) for g in found} == {
        ("unreferenced output", stale.folder), ("stamped copies", stamped.parent),
        ("dead temporary", dead), ("partial results", partial)}
    assert next(g for g in found if g.path == stale.folder).bytes == freed_bytes(stale.folder) > 500
    remove(found)
    assert not stale.folder.exists() and not dead.exists() and live.exists()
    assert all(o.folder.is_dir() for o in (normalize_old, normalize, fpca, by_run))


def test_a_file_hard_linked_elsewhere_frees_nothing(tmp_path: Path) -> None:
    out = _write(tmp_path, "fpca", "aaaaaaaaaaaa", size=1000)
    alone = freed_bytes(out.folder)
    os.link(out.folder / "data.bin", tmp_path / "run-copy.bin")  # a run folder's copy
    assert freed_bytes(out.folder) == alone - 1000
