"""Manifests: the checksum of each file of an artifact, and what verify_folder finds against them."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from pipeline.core.artifacts.manifest import Manifest, describe, manifest_path, verify_folder, write_manifest
from pipeline.core.io.checksums import file_checksum
from pipeline.core.io.files import read_json, write_table


def _table(n: int) -> pa.Table:
    return pa.table({"subject": pa.array([1] * n, pa.int16()), "q4": [float(i) for i in range(n)]})


def test_a_file_and_a_folder_artifact_record_each_files_checksum(tmp_path: Path) -> None:
    write_table(_table(50), tmp_path / "one.parquet")
    write_manifest(tmp_path / "one.parquet", describe("one", 1, "normalize", _table(50)))
    assert read_json(manifest_path(tmp_path / "one.parquet"))["checksums"] == {
        "one.parquet": file_checksum(tmp_path / "one.parquet")}
    folder = tmp_path / "parts"
    folder.mkdir()
    for name in ("subject-01.parquet", "subject-02.parquet"):
        write_table(_table(10), folder / name)
    write_manifest(folder, Manifest("parts", 1, "identify", rows=20,
                                    partitions={"subject-01.parquet": 10, "subject-02.parquet": 10}))
    recorded = read_json(manifest_path(folder))["checksums"]
    assert recorded == {n: file_checksum(folder / n) for n in ("subject-01.parquet", "subject-02.parquet")}
    assert verify_folder(tmp_path) == []


def test_a_flipped_bit_passes_the_footer_but_not_the_checksum(tmp_path: Path) -> None:
    path = tmp_path / "one.parquet"
    write_table(_table(5000), path)
    write_manifest(path, describe("one", 1, "normalize", _table(5000)))
    expected = file_checksum(path)
    data = bytearray(path.read_bytes())
    data[200] ^= 0x10  # in the first data page
    path.write_bytes(bytes(data))
    assert verify_folder(tmp_path, checksums=False) == []  # the footer and row count still agree
    [problem] = verify_folder(tmp_path)
    assert problem == f"{path}: checksum {expected}, found {file_checksum(path)}"


def test_a_manifest_without_checksums_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "one.parquet"
    write_table(_table(5), path)
    write_manifest(path, describe("one", 1, "normalize", _table(5)))
    raw = read_json(manifest_path(path))
    del raw["checksums"]
    manifest_path(path).write_text(__import__("json").dumps(raw))
    [problem] = verify_folder(tmp_path)
    assert "records no checksum" in problem and "one.parquet" in problem
