"""The manifest written beside every artifact: what it holds, so a reader can check it is whole.

``<artifact file or folder>.manifest.json`` holds the artifact's name, its
format version, the stage that wrote it, its row count and its rows per
subject (and, for a folder, per partition file). A reader compares what it
finds with it (:func:`read_manifest`, :func:`check_rows`): a missing
partition, a truncated file or an older format is an error naming the file
and the stage to rerun.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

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
    """

    artifact: str
    format_version: int
    producer: str
    rows: int
    rows_per_subject: dict[str, int] = field(default_factory=dict)
    partitions: dict[str, int] = field(default_factory=dict)


def manifest_path(artifact_path: Path) -> Path:
    """``<file or folder>.manifest.json`` beside the artifact."""
    return artifact_path.with_name(artifact_path.name + ".manifest.json")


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
    """Write the manifest beside the artifact (atomically)."""
    return write_json(asdict(manifest), manifest_path(artifact_path))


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


def verify_folder(folder: Path) -> list[str]:
    """What is wrong with the artifacts in ``folder`` against their manifests (empty: all whole).

    Every ``*.manifest.json`` under ``folder`` is checked: its artifact exists,
    and each Parquet file (or partition of a folder artifact) opens and holds
    the rows the manifest promises. Reads only the Parquet footers.
    """
    import pyarrow.parquet as pq

    problems: list[str] = []
    for path in sorted(folder.rglob("*.manifest.json")):
        artifact = path.with_name(path.name[: -len(".manifest.json")])
        try:
            manifest = Manifest(**read_json(path))
        except (DataError, TypeError) as exc:
            problems.append(f"{path}: unreadable manifest ({exc})")
            continue
        if not artifact.exists():
            problems.append(f"{artifact}: missing")
            continue
        files = ({artifact.name: artifact} if artifact.is_file()
                 else {name: artifact / name for name in manifest.partitions})
        expected = {artifact.name: manifest.rows} if artifact.is_file() else dict(manifest.partitions)
        for name, file in files.items():
            try:
                rows = pq.ParquetFile(file).metadata.num_rows
            except (OSError, pa.ArrowException) as exc:
                problems.append(f"{file}: cannot be read ({exc})")
                continue
            if rows != expected[name]:
                problems.append(f"{file}: {rows} rows, its manifest says {expected[name]}")
    return problems
