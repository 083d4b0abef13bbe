"""The manifest written beside every artifact: what it holds, so a reader can check it is whole.

``<artifact file or folder>.manifest.json`` holds the artifact's name, its
format version, the stage that wrote it, its row count, its rows per
subject (and, for a folder, per partition file) and the content checksum of
each of its files (:mod:`pipeline.core.io.checksums`), taken when the manifest
is written, after the files. A reader compares what it finds with it
(:func:`read_manifest`, :func:`check_rows`): a missing partition, a truncated
file or an older format is an error naming the file and the stage to rerun.
:func:`verify_folder` checks every artifact of a folder, bytes included: a
flipped bit is found there, not by the reader (the runner verifies each
upstream output once per run, before a stage reads it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.core.io.checksums import checksums_of, mismatches
from pipeline.core.io.files import read_json, write_json
from pipeline.core.vocabulary.errors import DataError


@dataclass(frozen=True)
class Manifest:
    """What an artifact holds.

    Attributes
    ----------
    artifact : str
        Contract name (``joints``, ``calibration``, ...).
    format_version : int
        Version of the contract's on-disk format.
    producer : str
        The stage that writes it.
    rows : int
        Total rows.
    rows_per_subject : dict of str to int
        Rows of each subject (keys are subject ids as strings, JSON style); empty
        for tables without a subject column.
    partitions : dict of str to int
        Rows of each file of a folder artifact; empty for a single file.
    checksums : dict of str to str
        Content checksum of each file (:func:`pipeline.core.io.checksums.file_checksum`): by partition
        name for a folder artifact, by the file's own name for a single file. Filled by
        :func:`write_manifest` from the files on disk.
    """

    artifact: str
    format_version: int
    producer: str
    rows: int
    rows_per_subject: dict[str, int] = field(default_factory=dict)
    partitions: dict[str, int] = field(default_factory=dict)
    checksums: dict[str, str] = field(default_factory=dict)

    def files(self, artifact_path: Path) -> dict[str, int]:
        """Rows of each file of the artifact at ``artifact_path``, by name: a folder's partitions, or the file."""
        return dict(self.partitions) if artifact_path.is_dir() else {artifact_path.name: self.rows}

    @staticmethod
    def file_folder(artifact_path: Path) -> Path:
        """The folder the names of :meth:`files` and :attr:`checksums` are relative to: a folder artifact itself,
        a single file's parent."""
        return artifact_path if artifact_path.is_dir() else artifact_path.parent


#: What a manifest's name adds to its artifact's.
MANIFEST_SUFFIX = ".manifest.json"


def manifest_path(artifact_path: Path) -> Path:
    """``<file or folder>.manifest.json`` beside the artifact."""
    return artifact_path.with_name(artifact_path.name + MANIFEST_SUFFIX)


def rows_per_subject(table: pa.Table) -> dict[str, int]:
    """Row counts by the ``subject`` column (empty if the table has none)."""
    if "subject" not in table.column_names or table.num_rows == 0:
        return {}
    ids, counts = np.unique(table.column("subject").to_numpy(), return_counts=True)
    return {str(int(s)): int(c) for s, c in zip(ids, counts, strict=True)}


def describe(artifact: str, version: int, producer: str, table: pa.Table,
             partitions: Mapping[str, int] | None = None) -> Manifest:
    """The manifest of ``table`` (the whole artifact's rows)."""
    return Manifest(artifact=artifact, format_version=version, producer=producer, rows=int(table.num_rows),
                    rows_per_subject=rows_per_subject(table), partitions=dict(partitions or {}))


def write_manifest(artifact_path: Path, manifest: Manifest) -> Path:
    """Write the manifest beside the artifact (atomically), with the checksum of each of its files.

    The files must be written whole first: their checksums are taken now,
    from the bytes on disk (a folder artifact's from the partitions the
    manifest lists).
    """
    names = manifest.files(artifact_path)
    checksums = checksums_of(manifest.file_folder(artifact_path), names)
    return write_json(asdict(replace(manifest, checksums=checksums)), manifest_path(artifact_path))


def read_manifest(artifact_path: Path, artifact: str, version: int, producer: str) -> Manifest:
    """The manifest of an artifact, checked for name and format version.

    Raises
    ------
    DataError
        If it is missing (the artifact was not written whole), names another
        artifact, or has another format version than this code's.
    """
    path = manifest_path(artifact_path)
    hint = f"rerun `python -m pipeline +stage={producer}`"
    if not path.exists():
        raise DataError(f"{artifact_path}: no manifest {path.name} (incomplete or from an older version); {hint}")
    raw = read_json(path)
    try:
        manifest = Manifest(**raw)
    except TypeError as exc:
        raise DataError(f"{path}: not a manifest of this pipeline ({exc}); {hint}") from None
    if manifest.artifact != artifact:
        raise DataError(f"{path}: manifest of {manifest.artifact!r}, expected {artifact!r}")
    if manifest.format_version != version:
        raise DataError(
            f"{artifact_path}: format version {manifest.format_version}, this code reads version {version}; {hint}"
        )
    return manifest


def check_rows(artifact_path: Path, manifest: Manifest, table: pa.Table, *, partition: str | None = None) -> None:
    """The rows read must be the rows the manifest promises (whole artifact, or one partition)."""
    expected = manifest.rows if partition is None else manifest.partitions.get(partition)
    where = artifact_path if partition is None else artifact_path / partition
    if expected is None:
        raise DataError(f"{where}: not listed in the manifest; rerun `python -m pipeline +stage={manifest.producer}`")
    if table.num_rows != expected:
        raise DataError(
            f"{where}: {table.num_rows} rows, its manifest says {expected}; "
            f"rerun `python -m pipeline +stage={manifest.producer}`"
        )


def verify_folder(folder: Path, *, checksums: bool = True) -> list[str]:
    """What is wrong with the artifacts in ``folder`` against their manifests (empty: all whole).

    Every ``*.manifest.json`` under ``folder`` is checked: it can be read, its
    artifact exists, each Parquet file (or partition of a folder artifact)
    opens and holds the rows the manifest promises, and (``checksums``) each
    file's bytes match the checksum the manifest recorded (a mismatch names
    the file, the checksum expected and the one found). Without
    ``checksums`` it reads only the Parquet footers: the caller has checked
    the bytes otherwise (:meth:`pipeline.core.runs.store.StageOutput.problems`).
    """
    import pyarrow.parquet as pq

    problems: list[str] = []
    for path in sorted(folder.rglob(f"*{MANIFEST_SUFFIX}")):
        artifact = path.with_name(path.name[: -len(MANIFEST_SUFFIX)])
        try:
            manifest = Manifest(**read_json(path))
        except (DataError, TypeError) as exc:
            problems.append(f"{path}: unreadable manifest ({exc})")
            continue
        if not artifact.exists():
            problems.append(f"{artifact}: missing")
            continue
        base = manifest.file_folder(artifact)
        expected = manifest.files(artifact)
        for name, rows in expected.items():
            file = base / name
            try:
                found = pq.ParquetFile(file).metadata.num_rows
            except (OSError, pa.ArrowException) as exc:
                problems.append(f"{file}: cannot be read ({exc})")
                continue
            if found != rows:
                problems.append(f"{file}: {found} rows, its manifest says {rows}")
        if not checksums:
            continue
        unrecorded = sorted(set(expected) - set(manifest.checksums))
        if unrecorded:
            problems.append(f"{path}: records no checksum of {unrecorded} (written by an older version)")
        problems += mismatches(base, {n: c for n, c in manifest.checksums.items() if n in expected})
    return problems
