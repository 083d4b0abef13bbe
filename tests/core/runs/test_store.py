"""Keyed stage outputs: keys, atomic completion, same-key races, aliases, stale temporaries."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.core.io.files import clean_stale_temporaries, temporary_name
from pipeline.core.runs.store import OUTPUT_FILE, StageOutput, output_key, point_alias, resolve_alias


def test_key_depends_on_settings_inputs_and_format_not_on_order() -> None:
    base = output_key("fpca", 1, {"n_components": 8, "smoothing": 0.0}, {"normalize": "abc"})
    assert base == output_key("fpca", 1, {"smoothing": 0.0, "n_components": 8}, {"normalize": "abc"})
    assert base != output_key("fpca", 1, {"n_components": 3, "smoothing": 0.0}, {"normalize": "abc"})
    assert base != output_key("fpca", 1, {"n_components": 8, "smoothing": 0.0}, {"normalize": "abd"})
    assert base != output_key("fpca", 2, {"n_components": 8, "smoothing": 0.0}, {"normalize": "abc"})
    assert base != output_key("plan", 1, {"n_components": 8, "smoothing": 0.0}, {"normalize": "abc"})
    assert len(base) == 12 and int(base, 16) >= 0


def _output(root: Path, key: str = "k1") -> StageOutput:
    return StageOutput(root, "fpca", key, {"settings": {"n": 1}})


def test_an_output_is_complete_only_after_its_block_ends(tmp_path: Path) -> None:
    out = _output(tmp_path)
    with out.writing() as tmp:
        (tmp / "basis.parquet").write_text("x")
        assert not out.is_complete() and not out.folder.exists()
    assert out.is_complete() and (out.folder / "basis.parquet").read_text() == "x"
    assert out.read_description()["key"] == "k1"
    assert [p.name for p in (tmp_path / "fpca").iterdir()] == ["k1"]


def test_a_failed_write_leaves_nothing_and_keeps_the_previous_output(tmp_path: Path) -> None:
    out = _output(tmp_path)
    with out.writing() as tmp:
        (tmp / "a").write_text("first")
    with pytest.raises(RuntimeError), out.writing() as tmp:
        (tmp / "a").write_text("second")
        raise RuntimeError("crash")
    assert (out.folder / "a").read_text() == "first"
    assert sorted(p.name for p in (tmp_path / "fpca").iterdir()) == ["k1"]


def test_a_second_run_of_the_same_key_keeps_the_first_copy(tmp_path: Path) -> None:
    first, second = _output(tmp_path), _output(tmp_path)
    with second.writing() as tmp2:
        (tmp2 / "a").write_text("same")
        with first.writing() as tmp1:
            (tmp1 / "a").write_text("same")
    assert (first.folder / "a").read_text() == "same"
    assert sorted(p.name for p in (tmp_path / "fpca").iterdir()) == ["k1"]


def test_an_incomplete_folder_of_the_key_is_replaced(tmp_path: Path) -> None:
    out = _output(tmp_path)
    out.folder.mkdir(parents=True)
    (out.folder / "half").write_text("")
    with out.writing() as tmp:
        (tmp / "whole").write_text("")
    assert sorted(p.name for p in out.folder.iterdir()) == [OUTPUT_FILE, "whole"]


def test_alias_points_at_the_newest_key(tmp_path: Path) -> None:
    for key in ("k1", "k2"):
        out = _output(tmp_path, key)
        with out.writing():
            pass
        point_alias(out, "all")
        assert resolve_alias(tmp_path, "fpca", "all") == key
    assert (tmp_path / "fpca" / "all" / OUTPUT_FILE).exists()
    assert resolve_alias(tmp_path, "fpca", "class-transitive") is None


def test_alias_moves_a_real_folder_aside_never_deletes_it(tmp_path: Path) -> None:
    (tmp_path / "fpca" / "all").mkdir(parents=True)
    (tmp_path / "fpca" / "all" / "basis.parquet").write_text("old layout")
    out = _output(tmp_path)
    with out.writing():
        pass
    point_alias(out, "all")
    assert resolve_alias(tmp_path, "fpca", "all") == "k1"
    assert (tmp_path / "fpca" / "all.unkeyed" / "basis.parquet").read_text() == "old layout"


def test_stale_temporaries_of_dead_processes_are_removed_live_ones_kept(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    host = socket.gethostname().replace("-", "_")
    stale = tmp_path / "fpca" / f".tmp-{host}-{dead_pid}-deadbeef-k1"
    stale.mkdir(parents=True)
    (stale / "basis.parquet").write_text("half")
    live = tmp_path / "fpca" / temporary_name("k2")
    live.mkdir()
    other_host = tmp_path / "fpca" / f".tmp-elsewhere-{dead_pid}-deadbeef-k3"
    other_host.mkdir()
    assert f"-{os.getpid()}-" in live.name
    removed = clean_stale_temporaries(tmp_path)
    assert removed == [stale]
    assert not stale.exists() and live.exists() and other_host.exists()


def _parquet_output(root: Path) -> StageOutput:
    """An output holding one table with its manifest (the way every contract writes one) and a plain file."""
    import pyarrow as pa

    from pipeline.core.artifacts.manifest import describe, write_manifest
    from pipeline.core.io.files import write_table

    out = _output(root)
    with out.writing() as tmp:
        table = pa.table({"subject": pa.array([1, 1, 2], pa.int16()), "q1": [0.1, 0.2, 0.3]})
        write_table(table, tmp / "t.parquet")
        write_manifest(tmp / "t.parquet", describe("t", 1, "fpca", table))
        (tmp / "run").mkdir()
        (tmp / "run" / "summary.json").write_text("{}")
    return out


def test_output_json_lists_the_checksum_of_every_file(tmp_path: Path) -> None:
    from pipeline.core.io.checksums import file_checksum

    out = _parquet_output(tmp_path)
    files = out.read_description()["files"]
    assert sorted(files) == ["run/summary.json", "t.parquet", "t.parquet.manifest.json"]
    assert all(files[name] == file_checksum(out.folder / name) for name in files)
    assert out.problems() == []


def test_a_flipped_byte_a_deleted_manifest_and_a_missing_listing_are_problems(tmp_path: Path) -> None:
    out = _parquet_output(tmp_path)
    path = out.folder / "t.parquet"
    data = bytearray(path.read_bytes())
    expected = out.read_description()["files"]["t.parquet"]
    data[len(data) // 3] ^= 0x01
    path.write_bytes(bytes(data))
    problem = out.problems()[0]  # the checksum's, first (the footer's own check may follow)
    assert str(path) in problem and expected in problem and "found xxh3_128:" in problem
    (out.folder / "t.parquet.manifest.json").unlink()
    assert any("t.parquet.manifest.json: missing" in p for p in out.problems())
    (out.folder / OUTPUT_FILE).write_text('{"key": "k1"}')  # an output.json of an older version
    assert "lists no checksums" in out.problems()[0]


def test_replace_puts_the_new_output_in_place_of_a_complete_one(tmp_path: Path) -> None:
    out = _output(tmp_path)
    with out.writing() as tmp:
        (tmp / "a").write_text("damaged")
    with out.writing(replace=True) as tmp:
        (tmp / "a").write_text("recomputed")
    assert (out.folder / "a").read_text() == "recomputed" and out.problems() == []
    assert sorted(p.name for p in (tmp_path / "fpca").iterdir()) == ["k1"]  # the old one removed


def test_the_fingerprint_follows_the_bytes_not_the_key(tmp_path: Path) -> None:
    out = _output(tmp_path)
    with out.writing() as tmp:
        (tmp / "a").write_text("one")
    first = out.fingerprint()
    with out.writing(replace=True) as tmp:
        (tmp / "a").write_text("one")
    assert out.fingerprint() == first
    with out.writing(replace=True) as tmp:
        (tmp / "a").write_text("two")
    assert out.fingerprint() != first
