"""Atomic writes and clear read errors (pipeline.core.io.files)."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest

from pipeline.core.io.files import atomic_path, read_json, read_table, write_json, write_table
from pipeline.core.vocabulary.errors import DataError, MissingInputError


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "t.parquet"
    write_table(pa.table({"a": [1, 2]}), path)
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_bytes(b"half a file")
        raise RuntimeError("interrupted")
    assert read_table(path).column("a").to_pylist() == [1, 2]
    assert [p.name for p in tmp_path.iterdir()] == ["t.parquet"]


def test_a_folder_is_replaced_whole(tmp_path: Path) -> None:
    folder = tmp_path / "joints"
    with atomic_path(folder) as tmp:
        tmp.mkdir()
        (tmp / "old.txt").write_text("old")
    with atomic_path(folder) as tmp:
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in folder.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joints"]


def test_missing_file_names_the_stage_to_run(tmp_path: Path) -> None:
    with pytest.raises(MissingInputError, match=r"\+stage=identify"):
        read_table(tmp_path / "joints", producer="identify")


def test_missing_column_and_broken_file_are_named(tmp_path: Path) -> None:
    path = tmp_path / "t.parquet"
    write_table(pa.table({"a": [1]}), path)
    with pytest.raises(DataError, match=r"lacks column\(s\) \['b'\]"):
        read_table(path, required=["a", "b"])
    path.write_bytes(b"not parquet")
    with pytest.raises(DataError, match=str(path)):
        read_table(path)


def test_json_is_written_sorted_and_read_back(tmp_path: Path) -> None:
    path = write_json({"b": 1, "a": [1, 2]}, tmp_path / "m.json")
    assert path.read_text().index('"a"') < path.read_text().index('"b"')
    assert read_json(path) == {"a": [1, 2], "b": 1}
    path.write_text("{broken")
    with pytest.raises(DataError, match="not valid JSON"):
        read_json(path)


def test_a_full_disk_is_one_error_naming_the_file_and_nothing_is_left(tmp_path: Path, monkeypatch) -> None:
    """ENOSPC from Python (JSON), from Arrow (its OSError, or only its message) becomes a DiskFullError."""
    import errno

    import pyarrow.parquet as pq

    from pipeline.core.io import files
    from pipeline.core.vocabulary.errors import DiskFullError

    write_json({"old": 1}, tmp_path / "kept.json")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(DiskFullError, match=r"kept\.json: no space left on device \(ENOSPC\)"):
        write_json({"new": 2}, tmp_path / "kept.json")
    monkeypatch.undo()
    assert read_json(tmp_path / "kept.json") == {"old": 1}
    for raised in (OSError(errno.ENOSPC, "No space left on device"),
                   OSError("IOError: error writing to file. Detail: [errno 28] No space left on device")):
        def arrow_full(*args, raised=raised, **kwargs):
            raise raised

        monkeypatch.setattr(pq, "write_table", arrow_full)
        with pytest.raises(DiskFullError, match=r"t\.parquet: no space left on device \(ENOSPC\)"):
            write_table(pa.table({"a": [1]}), tmp_path / "t.parquet")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.json"]  # no temporary, no half-written file
    assert not files.is_disk_full(OSError(errno.EACCES, "Permission denied"))
