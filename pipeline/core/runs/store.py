"""Stage outputs addressed by what made them: keys, keyed folders, aliases and temporaries.

Every stage output lives in ``<root>/<stage>/<key>/`` (the raw dataset of the
synth stage in ``data/raw/<dataset>/<key>/``), where the key is a hash
of the stage's own resolved settings, the keys of the outputs it read and the
format version of what it writes (:func:`output_key`). Different settings give
different keys, so both outputs are kept; the same settings give the same key,
so a complete output is found and reused (the stage cache).

A folder is complete when its ``output.json`` exists: it is written last,
inside a temporary folder (``.tmp-<host>-<pid>-<random>-<key>``) that is
renamed into place in one step, so a reader never sees half an output and two
runs with the same key can race safely (the contents are identical; the
first rename wins, the second run discards its copy). A run that must
replace the output (a forced recomputation, a damaged output) renames the
old folder aside, its own in, then removes the old one
(:func:`pipeline.core.io.files.swap_folder`). ``output.json`` lists the
content checksum of every file the output was written with
(:mod:`pipeline.core.io.checksums`; a file an artifact's manifest covers
carries the checksum recorded there), so a complete output is whole only if
each listed file is there with those bytes (:meth:`StageOutput.problems`): a
flipped byte, a deleted manifest or a truncated file makes it damaged, and
the runner recomputes it. Files added to a complete output later (the raw
dataset's C3D export, stamped copies of recordings) are not listed. Readable aliases
(``<stage>/<alias>``, e.g. the selection tag ``all``) are symbolic links to the
newest key, replaced atomically (the raw dataset's is ``data/raw/<dataset>/latest``).

Temporaries carry their host and process id
(:func:`pipeline.core.io.files.temporary_name`), so
:func:`pipeline.core.io.files.clean_stale_temporaries` can remove those of killed
runs and never touches a live run's.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.core.artifacts.manifest import MANIFEST_SUFFIX, Manifest, verify_folder
from pipeline.core.io.checksums import file_checksum, mismatches
from pipeline.core.io.files import read_json, swap_folder, temporary_name, write_json
from pipeline.core.vocabulary.errors import DataError

log = logging.getLogger(__name__)

OUTPUT_FILE = "output.json"  # written last: marks a complete output folder
#: The folder of an unfinished output's per-subject results, ``<stage folder>/.partial-<key>/`` (a rerun resumes).
PARTIAL_PREFIX = ".partial-"
FILES = "files"  # the key of output.json's checksum of each file of the output (relative path -> checksum)
KEY_LENGTH = 12  # hex digits of the key (48 bits: collisions negligible per dataset and stage)


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: equal settings give equal text (and keys)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def output_key(stage: str, format_version: int, settings: Mapping[str, Any], inputs: Mapping[str, str]) -> str:
    """The key of a stage output.

    Parameters
    ----------
    stage : str
    format_version : int
        Version of the stage's output format; bumping it invalidates every cached output.
    settings : mapping
        The stage's own resolved settings (only what changes its output).
    inputs : mapping of str to str
        Key of each output the stage reads, by stage name.
    """
    text = canonical_json({"stage": stage, "format": format_version, "settings": settings, "inputs": dict(inputs)})
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]


@dataclass(frozen=True)
class StageOutput:
    """One stage output folder, ``<root>/<stage>/<key>`` (or ``<home>/<key>``).

    Attributes
    ----------
    root : Path
        ``data/processed/<dataset>`` (the raw root ``data/raw`` for the synth stage).
    stage : str
    key : str
    description : dict
        What made it: settings, input keys, format version (written to ``output.json``).
    home : Path, optional
        The folder of the stage's keyed outputs and aliases when it is not ``<root>/<stage>``:
        ``data/raw/<dataset>`` for the synth stage's raw dataset.
    """

    root: Path
    stage: str
    key: str
    description: dict[str, Any]
    home: Path | None = None

    @property
    def folder(self) -> Path:
        """``<root>/<stage>/<key>`` (``<home>/<key>``)."""
        return (self.home if self.home is not None else self.root / self.stage) / self.key

    def is_complete(self) -> bool:
        """The folder exists and holds ``output.json`` (it was renamed into place whole)."""
        return (self.folder / OUTPUT_FILE).is_file()

    @contextmanager
    def writing(self, replace: bool = False) -> Iterator[Path]:
        """Yield a temporary folder to write the output into; on success it becomes :attr:`folder`.

        ``output.json`` is written last, with the checksum of every file
        (:func:`contents`), then the folder is renamed into place. If another
        run completed the same key meanwhile, its folder is kept and this
        one's copy removed (same key, same content), unless ``replace``: then
        whatever is at :attr:`folder` (a damaged output, one a forced run
        recomputes, one recorded with other settings) is renamed aside and
        removed once the new one is in place, so the folder always ends as
        this run wrote it. On an exception the temporary is removed and
        nothing at :attr:`folder` changes.
        """
        parent = self.folder.parent
        parent.mkdir(parents=True, exist_ok=True)
        tmp = parent / temporary_name(self.key)
        tmp.mkdir()
        try:
            yield tmp
            description = {**self.description, "key": self.key, "stage": self.stage, FILES: contents(tmp)}
            write_json(description, tmp / OUTPUT_FILE)
            if replace and self.folder.exists():
                swap_folder(tmp, self.folder)
                return
            try:
                tmp.rename(self.folder)
            except OSError:
                if not self.is_complete():
                    # An incomplete folder of this key (e.g. from a crash of an older version): replace it.
                    shutil.rmtree(self.folder, ignore_errors=True)
                    tmp.rename(self.folder)
                else:
                    log.info("%s: completed meanwhile by another run with the same settings; kept that one",
                             self.folder)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def problems(self) -> list[str]:
        """What is wrong with a complete output (empty: it is whole and may be reused).

        Its ``output.json`` must be readable and list its files' checksums;
        every listed file must be there with those bytes (a mismatch names the
        file, the checksum expected and the one found); every artifact's
        manifest must be readable and match its files' rows
        (:func:`pipeline.core.artifacts.manifest.verify_folder`, footers only:
        the bytes were checked here).
        """
        path = self.folder / OUTPUT_FILE
        try:
            description = read_json(path)
        except (OSError, DataError) as exc:
            return [f"{path}: unreadable ({exc})"]
        files = description.get(FILES) if isinstance(description, dict) else None
        if not isinstance(files, dict):
            return [f"{path}: lists no checksums of the output's files (written by an older version)"]
        return mismatches(self.folder, files) + verify_folder(self.folder, checksums=False)

    def fingerprint(self) -> str:
        """A hash of the checksums of a complete output's files: another one means other bytes, same key or not."""
        files = self.read_description().get(FILES, {})
        return hashlib.sha256(canonical_json(files).encode()).hexdigest()[:16]

    def read_description(self) -> dict[str, Any]:
        """``output.json`` of a complete output."""
        path = self.folder / OUTPUT_FILE
        if not path.exists():
            raise DataError(f"{self.folder}: not a complete {self.stage} output (no {OUTPUT_FILE})")
        description: dict[str, Any] = read_json(path)
        return description


def contents(folder: Path) -> dict[str, str]:
    """The checksum of every file under ``folder`` by relative path (``output.json`` and links left out).

    A file an artifact's manifest covers takes the checksum recorded there,
    taken when the file was written; the others are hashed now.
    """
    recorded: dict[str, str] = {}
    for path in folder.rglob(f"*{MANIFEST_SUFFIX}"):
        artifact = path.with_name(path.name[: -len(MANIFEST_SUFFIX)])
        try:
            manifest = Manifest(**read_json(path))
        except (DataError, TypeError):
            continue  # hashed below like any file; verify_folder reports the manifest
        base = Manifest.file_folder(artifact)
        recorded.update({(base / name).relative_to(folder).as_posix(): c for name, c in manifest.checksums.items()})
    files = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if rel == OUTPUT_FILE or path.is_symlink() or not path.is_file():
            continue
        files[rel] = recorded.get(rel) or file_checksum(path)
    return files


def move_aside(path: Path) -> Path:
    """Rename ``path`` (an output of the layout before keyed folders) to ``<name>.unkeyed`` (or ``.unkeyed-2``, ...).

    Never deletes anything; returns the new path.
    """
    aside = path.with_name(f"{path.name}.unkeyed")
    n = 2
    while aside.exists():
        aside, n = path.with_name(f"{path.name}.unkeyed-{n}"), n + 1
    path.rename(aside)
    return aside


def point_alias(output: StageOutput, alias: str) -> Path:
    """Make ``<root>/<stage>/<alias>`` (``<home>/<alias>``) a symbolic link to the output's key folder (atomically).

    A real folder in the alias's place (an output of the layout before keyed
    folders) is moved aside to ``<alias>.unkeyed`` (or ``.unkeyed-2``, ...), never
    deleted, and a warning names both.
    """
    link = output.folder.parent / alias
    if link.exists() and not link.is_symlink():
        aside = move_aside(link)
        log.warning("%s was a folder where the alias of the newest %s output goes; moved it to %s",
                    link, output.stage, aside)
    tmp = link.with_name(temporary_name(alias))
    os.symlink(output.key, tmp)
    os.replace(tmp, link)
    return link


def resolve_alias(root: Path, stage: str, alias: str) -> str | None:
    """The key an alias points at, or None if there is no such alias."""
    link = root / stage / alias
    return os.readlink(link) if link.is_symlink() else None
