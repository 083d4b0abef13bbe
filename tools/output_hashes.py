"""Hashes of a run's outputs, to show that a change leaves them byte-identical.

``python tools/output_hashes.py <run folder> [--data data] [--no-keys] > hashes.txt``

Every Parquet and JSON file under ``data/raw`` and ``data/processed`` (the
keyed folders: ``raw/<dataset>/<key>/``, ``processed/<dataset>/<stage>/<key>/``;
aliases are links and not followed) is hashed by its bytes. The keys hash the
code too, so two code versions write the same content under other keys:
``--no-keys`` prints each key folder as ``<key>`` and leaves out the
``output.json`` files (which name the keys and the code), so their lists
compare. The run folder's Parquet tables (the plan tables carry wall-clock
columns, ``runtime_*``) are hashed by content with their timing columns left
out. ``.rrd`` files and PNGs are not hashed (recording ids and renderer
metadata differ between runs).
"""

from __future__ import annotations

import argparse
import hashlib
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

TIMING = re.compile(r"runtime|_ms$|seconds")
KEY_FOLDER = re.compile(r"(?<=/)[0-9a-f]{12}(?=/)")  # store.KEY_LENGTH hex digits


def file_hash(path: Path) -> str:
    """The first 16 hex digits of the SHA-256 of the file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def table_hash(path: Path) -> str:
    """The first 16 hex digits of the SHA-256 of a Parquet table's content, its timing columns left out."""
    table = pq.read_table(path)
    keep = [c for c in table.column_names if not TIMING.search(c)]
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.select(keep).schema) as writer:
        writer.write_table(table.select(keep))
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--data", type=Path, default=Path("data"))
    parser.add_argument("--no-keys", action="store_true", help="key folders as <key>, output.json files left out")
    args = parser.parse_args()
    lines = []
    for path in sorted(p for p in args.data.rglob("*") if p.suffix in (".parquet", ".json") and p.is_file()):
        if args.no_keys and path.name == "output.json":
            continue
        name = KEY_FOLDER.sub("<key>", path.as_posix()) if args.no_keys else str(path)
        lines.append(f"{file_hash(path)}  {name}")
    print("\n".join(sorted(lines, key=lambda line: line.split("  ", 1)[1])))
    for path in sorted(args.run_dir.rglob("*.parquet")):
        print(f"{table_hash(path)}  {path.relative_to(args.run_dir)} (content, timing columns left out)")


if __name__ == "__main__":
    main()
