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
first rename wins, the second run discards its copy). Readable aliases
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

from pipeline.core.io.files import read_json, swap_folder, temporary_name, write_json
from pipeline.core.vocabulary.errors import DataError

log = logging.getLogger(__name__)

OUTPUT_FILE = "output.json"  # written last: marks a complete output folder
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

        ``output.json`` is written last, then the folder is renamed into place.
        If another run completed the same key meanwhile, its folder is kept and
        this one's copy removed (same key, same content), unless ``replace``:
        then the complete folder is renamed aside and removed once the new one
        is in place (a re-recording: the same data, another recording). On an
        exception the temporary is removed and nothing at :attr:`folder` changes.
        """
        parent = self.folder.parent
        parent.mkdir(parents=True, exist_ok=True)
        tmp = parent / temporary_name(self.key)
        tmp.mkdir()
        try:
            yield tmp
            write_json({**self.description, "key": self.key, "stage": self.stage}, tmp / OUTPUT_FILE)
            if replace and self.is_complete():
                swap_folder(tmp, self.folder)
                return
            try:
                tmp.rename(self.folder)
            except OSError:
                if not self.is_complete():
                    # An incomplete folder of this key (e.g. from a crash of an older version): replace it.
                    shutil.rmtree(self.folder, ignore_errors=True)
                    tmp.rename(self.folder)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def read_description(self) -> dict[str, Any]:
        """``output.json`` of a complete output."""
        path = self.folder / OUTPUT_FILE
        if not path.exists():
            raise DataError(f"{self.folder}: not a complete {self.stage} output (no {OUTPUT_FILE})")
        description: dict[str, Any] = read_json(path)
        return description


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
