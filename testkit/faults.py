"""Faults made on purpose, for the fault tests and ``tools/fault_probe.py``.

Used by ``tests/test_faults*.py`` and ``tests/core/runs``: damage to a cached
file (:func:`flip_bytes`, checked with :func:`sha256`), another writer holding
an MLflow SQLite store (:func:`runs_created` to wait for the run,
:func:`lock_store` to hold it; :func:`communicate_store_locked` for a run that
finds it held once its run exists), and the worker processes of a run about to be
killed (:func:`children_once_up`, then :func:`survivors_of_killing`).
"""

from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import psutil


def sha256(path: Path) -> str:
    """The file's SHA-256, hex."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def flip_bytes(path: Path, n_bytes: int, at: float = 0.4) -> None:
    """Invert ``n_bytes`` bytes of the file in place from ``at`` (0..1) of its length (inside a Parquet file's data
    pages, not its footer)."""
    data = bytearray(path.read_bytes())
    start = int(len(data) * at)
    for i in range(start, start + n_bytes):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def runs_created(db: Path) -> int:
    """How many runs the MLflow SQLite store ``db`` holds, read-only; 0 while it has no store or no runs table."""
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.1) as read:
            return int(read.execute("SELECT count(*) FROM runs").fetchone()[0])
    except sqlite3.Error:
        return 0


def lock_store(db: Path) -> sqlite3.Connection:
    """Another writer holding the SQLite store ``db``: an exclusive transaction, left open (roll it back and close
    the connection to release it)."""
    lock = sqlite3.connect(db, isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    return lock


def communicate_store_locked(run: subprocess.Popen, db: Path, timeout_s: float = 600.0) -> tuple[str, bool]:
    """Wait for ``run`` (text output on a pipe) while another writer holds its MLflow store ``db`` from the moment
    the run is created there to the end: its output, and whether the store was locked while ``run`` still went on.

    The run is created by MLflow's helper process once MLflow has imported (seconds), so ``run`` must work for
    longer than that for the lock to fall mid-run. The lock is released, and ``run`` killed if it is still going,
    however this returns.
    """
    lock, mid_run = None, False
    try:
        while lock is None and run.poll() is None:
            time.sleep(0.2)
            if runs_created(db):
                lock = lock_store(db)
                mid_run = run.poll() is None  # not when the run had ended while the lock was being taken
        out, _ = run.communicate(timeout=timeout_s)
    finally:
        if run.poll() is None:
            run.kill()
        if lock is not None:
            lock.rollback()
            lock.close()
    return out, mid_run


def children_once_up(run: subprocess.Popen, timeout_s: float) -> list[psutil.Process]:
    """The child processes of ``run`` once at least two are up (a process pool's workers, loky's resource tracker),
    a second later (the pool's full set); empty if none started within ``timeout_s`` or ``run`` ended first."""
    import psutil

    proc = psutil.Process(run.pid)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if len(proc.children(recursive=True)) >= 2:
            time.sleep(1.0)
            return proc.children(recursive=True)
        if run.poll() is not None:  # ended before its workers started (a zombie still "is running")
            break
        time.sleep(0.1)
    return []


def survivors_of_killing(run: subprocess.Popen, children: list[psutil.Process],
                         timeout_s: float = 10.0) -> list[psutil.Process]:
    """SIGKILL to ``run``'s pid alone (not its group), then the ``children`` still running ``timeout_s`` after."""
    import psutil

    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    _, alive = psutil.wait_procs(children, timeout=timeout_s)
    return [p for p in alive if p.is_running()]
