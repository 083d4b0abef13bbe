"""Content checksums: stable for the same bytes, different for one flipped bit, mismatches named."""

from __future__ import annotations

from pathlib import Path

import xxhash

from pipeline.core.io.checksums import CHUNK_BYTES, checksums_of, file_checksum, mismatches


def test_the_checksum_is_xxh3_128_of_the_bytes_read_in_chunks(tmp_path: Path) -> None:
    data = bytes(range(256)) * (CHUNK_BYTES // 256 * 2 + 3)  # more than two chunks
    path = tmp_path / "f"
    path.write_bytes(data)
    assert file_checksum(path) == "xxh3_128:" + xxhash.xxh3_128(data).hexdigest()


def test_one_flipped_bit_changes_it_and_mismatches_name_file_expected_and_found(tmp_path: Path) -> None:
    (tmp_path / "a").write_bytes(b"\x00" * 1000)
    (tmp_path / "b").write_bytes(b"b")
    expected = checksums_of(tmp_path, ["a", "b"])
    assert mismatches(tmp_path, expected) == []
    (tmp_path / "a").write_bytes(b"\x00" * 500 + b"\x01" + b"\x00" * 499)
    (tmp_path / "b").unlink()
    found = file_checksum(tmp_path / "a")
    assert mismatches(tmp_path, expected) == [f"{tmp_path / 'a'}: checksum {expected['a']}, found {found}",
                                              f"{tmp_path / 'b'}: missing"]
