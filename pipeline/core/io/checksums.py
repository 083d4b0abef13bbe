"""Content checksums of files: what a manifest records of each file's bytes, to find a damaged one.

A checksum is ``xxh3_128:<32 hex digits>``, the 128-bit XXH3 hash of the
file's bytes (:func:`file_checksum`). XXH3 is not cryptographic: it finds
damage (flipped bits, truncation, a file rewritten by hand), not tampering,
and hashes several GB/s on one core, so verifying every cached output costs
a small part of a warm run (``benchmarks/bench_cache.py`` measures it beside
SHA-256 and BLAKE3). The algorithm's name is part of the text, so a checksum
of another algorithm is never compared as if it were one of these.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import xxhash

ALGORITHM = "xxh3_128"
#: Bytes read at a time: large enough that the hash, not the calls, sets the speed.
CHUNK_BYTES = 1 << 22


def file_checksum(path: str | Path) -> str:
    """``xxh3_128:<hex>`` of the file's bytes (read in chunks of :data:`CHUNK_BYTES`)."""
    digest = xxhash.xxh3_128()
    with open(path, "rb") as handle:
        while chunk := handle.read(CHUNK_BYTES):
            digest.update(chunk)
    return f"{ALGORITHM}:{digest.hexdigest()}"


def mismatches(folder: Path, expected: dict[str, str]) -> list[str]:
    """What differs between the files under ``folder`` and ``expected`` (relative path -> checksum).

    One line per file that is missing or whose bytes do not match:
    ``<file>: checksum <expected>, found <found>`` (empty: every file matches).
    """
    problems = []
    for name, checksum in expected.items():
        path = folder / name
        if not path.is_file():
            problems.append(f"{path}: missing")
            continue
        try:
            found = file_checksum(path)
        except OSError as exc:
            problems.append(f"{path}: cannot be read ({exc.strerror or exc})")
            continue
        if found != checksum:
            problems.append(f"{path}: checksum {checksum}, found {found}")
    return problems


def checksums_of(folder: Path, names: Iterable[str]) -> dict[str, str]:
    """The checksum of each named file under ``folder``, by name."""
    return {name: file_checksum(folder / name) for name in names}
