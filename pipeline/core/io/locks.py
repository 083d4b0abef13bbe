"""A lock file shared by processes (imports nothing heavy, so the MLflow helper process can use it too)."""

from __future__ import annotations

import fcntl
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def exclusive_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (a lock file, created if needed) for the block.

    Serialises processes that would write the same thing (e.g. two runs
    generating one dataset): the second waits, then finds what the first wrote.
    The lock goes with the process, so a killed run never leaves it held.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
