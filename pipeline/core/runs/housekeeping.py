"""The stage outputs on disk as a whole: verify every one, and find what nothing refers to any more.

Behind ``python -m pipeline.runs verify`` and ``gc`` (:mod:`pipeline.runs.__main__`).
A keyed output is a folder named by a key (:data:`~pipeline.core.runs.store.KEY_LENGTH`
hex digits) in its stage's folder (``<processed>/<dataset>/<stage>/<key>``, the raw
dataset's ``<raw>/<dataset>/<key>``). :func:`verify` checks each against its
``output.json`` and manifests (:meth:`~pipeline.core.runs.store.StageOutput.problems`).
:func:`garbage` lists what can go: outputs no alias and no kept run refers to
(a run refers to the outputs its ``outputs.json`` lists; an output kept keeps the
outputs it was computed from, named in its ``output.json``), stamped copies of
recordings (``.stamped/``, remade when a run needs one), temporaries of runs that
are no longer running and per-subject results of unfinished outputs (``.partial-<key>/``).
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from pipeline.core.io.files import read_json, stale_temporaries
from pipeline.core.runs.rrlog import STAMPED_DIR
from pipeline.core.runs.store import KEY_LENGTH, OUTPUT_FILE, PARTIAL_PREFIX, StageOutput
from pipeline.core.vocabulary.errors import DataError

KEY_NAME = re.compile(rf"[0-9a-f]{{{KEY_LENGTH}}}")
#: The record of what a run used, in each run folder.
RUN_RECORD = "outputs.json"


def key_folders(folder: Path) -> Iterator[Path]:
    """Every keyed output folder under ``folder``, in path order (aliases, hidden folders and outputs' insides
    not entered)."""
    if not folder.is_dir():
        return
    for path in sorted(folder.iterdir()):
        if path.is_symlink() or not path.is_dir() or path.name.startswith("."):
            continue
        if KEY_NAME.fullmatch(path.name):
            yield path
        else:
            yield from key_folders(path)


def _output(folder: Path) -> StageOutput:
    return StageOutput(folder.parent.parent, folder.parent.name, folder.name, {}, home=folder.parent)


def verify(folders: Iterable[Path]) -> dict[Path, list[str]]:
    """What is wrong with each keyed output under ``folders`` (only the damaged or incomplete ones)."""
    damaged: dict[Path, list[str]] = {}
    for root in folders:
        for folder in key_folders(root):
            out = _output(folder)
            problems = out.problems() if out.is_complete() else [f"{folder}: incomplete (no {OUTPUT_FILE})"]
            if problems:
                damaged[folder] = problems
    return damaged


@dataclass(frozen=True)
class Garbage:
    """One thing :func:`garbage` found that can be removed.

    Attributes
    ----------
    path : Path
    kind : str
        ``unreferenced output``, ``stamped copies``, ``dead temporary`` or ``partial results``.
    bytes : int
        What removing it frees: its files' sizes, less those of files hard-linked elsewhere too
        (a run folder's copy of a recording keeps its bytes).
    """

    path: Path
    kind: str
    bytes: int


def freed_bytes(path: Path) -> int:
    """Bytes removing ``path`` frees: the files with no other hard link (links not followed)."""
    if path.is_symlink() or not path.exists():
        return 0
    files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file() and not p.is_symlink()]
    total = 0
    for file in files:
        stat = file.lstat()
        if stat.st_nlink == 1:
            total += stat.st_size
    return total


def referenced_by_runs(run_roots: Iterable[Path]) -> set[Path]:
    """The output folders the ``outputs.json`` of every run folder under ``run_roots`` lists (resolved)."""
    folders: set[Path] = set()
    for root in run_roots:
        if not root.is_dir():
            continue
        for record in root.rglob(RUN_RECORD):
            try:
                stages = read_json(record)
            except (OSError, DataError):
                continue
            if not isinstance(stages, dict):
                continue
            for entry in stages.values():
                if isinstance(entry, dict) and isinstance(entry.get("folder"), str):
                    folders.add(Path(entry["folder"]).resolve())
    return folders


def _aliased(home: Path) -> set[str]:
    """The keys the aliases (symbolic links) in a stage's folder point at."""
    return {os.readlink(p) for p in home.iterdir() if p.is_symlink()} if home.is_dir() else set()


def _kept(outputs: list[Path], run_refs: set[Path]) -> set[Path]:
    """The outputs an alias or a run refers to, and, transitively, those each was computed from."""
    by_key: dict[str, list[Path]] = {}
    for folder in outputs:
        by_key.setdefault(folder.name, []).append(folder)
    kept = {f for f in outputs if f.resolve() in run_refs or f.name in _aliased(f.parent)}
    todo = list(kept)
    while todo:
        folder = todo.pop()
        try:
            inputs = read_json(folder / OUTPUT_FILE).get("inputs", {})
        except (OSError, DataError, AttributeError):
            continue
        # An input is named by its stage and key; keys are hashes, so the key alone finds it.
        for key in (inputs.values() if isinstance(inputs, dict) else []):
            for other in by_key.get(str(key), []):
                if other not in kept:
                    kept.add(other)
                    todo.append(other)
    return kept


def garbage(folders: Iterable[Path], run_roots: Iterable[Path]) -> list[Garbage]:
    """What can be removed under ``folders``: see the module docstring. Sorted by kind, then path."""
    folders = [f for f in folders if f.is_dir()]
    outputs = [f for root in folders for f in key_folders(root)]
    kept = _kept(outputs, referenced_by_runs(run_roots))
    found = [Garbage(f, "unreferenced output", freed_bytes(f)) for f in outputs if f not in kept]
    dropped = {g.path for g in found}
    for root in folders:
        for path in sorted(root.rglob(STAMPED_DIR)):
            if path.is_dir() and not any(parent in dropped for parent in path.parents):
                found.append(Garbage(path, "stamped copies", freed_bytes(path)))
        found += [Garbage(p, "dead temporary", freed_bytes(p)) for p in stale_temporaries(root)
                  if not any(parent in dropped for parent in p.parents)]
        found += [Garbage(p, "partial results", freed_bytes(p)) for p in sorted(root.rglob(f"{PARTIAL_PREFIX}*"))
                  if p.is_dir()]
    return found


def remove(items: Iterable[Garbage]) -> int:
    """Remove what :func:`garbage` found; returns the bytes freed."""
    total = 0
    for item in items:
        if item.path.is_dir() and not item.path.is_symlink():
            shutil.rmtree(item.path, ignore_errors=True)
        else:
            item.path.unlink(missing_ok=True)
        total += item.bytes
    return total
