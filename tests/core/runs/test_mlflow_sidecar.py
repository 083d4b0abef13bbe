"""The MLflow helper process's pieces that need no MLflow: owners of runs, retries, one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from pipeline.core.runs.mlflow_sidecar import one_line, owner_alive, owner_tags, process_start, retry, retry_schedule


def test_a_run_owner_is_told_alive_by_host_pid_and_process_start() -> None:
    mine = owner_tags()
    assert mine["pipeline.pid"] == str(os.getpid()) and owner_alive(mine) is True
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert owner_alive(owner_tags(proc.pid)) is False  # ended (and reaped)
    if process_start(os.getpid()) is not None:  # Linux: a later process under the same pid is not the owner
        assert owner_alive(mine | {"pipeline.process_start": "1"}) is False
    assert owner_alive(mine | {"pipeline.host": "another-host"}) is None  # cannot be told from here
    assert owner_alive({}) is None


def test_an_sql_error_reads_as_one_line_without_the_statement() -> None:
    exc = RuntimeError("(sqlite3.OperationalError) database is locked\n[SQL: INSERT INTO metrics (key) VALUES (?)]\n"
                       "[parameters: ('a',)]\n(Background on this error at: https://sqlalche.me/e/20/e3q8)")
    assert one_line(exc) == "RuntimeError: (sqlite3.OperationalError) database is locked"


def test_a_write_is_retried_then_its_last_failure_raised() -> None:
    calls = []

    def flaky() -> str:
        calls.append(1)
        if len(calls) < 3:
            raise OSError("database is locked")
        return "done"

    assert retry(flaky, (0.0, 0.0, 0.0)) == "done" and len(calls) == 3
    attempts = []

    def locked() -> None:
        attempts.append(1)
        raise OSError("database is locked")

    with pytest.raises(OSError, match="locked"):
        retry(locked, (0.0, 0.0))
    assert len(attempts) == 3  # one attempt, then one after each pause
    delays, busy_ms = retry_schedule(60.0)
    assert len(delays) == 3 and delays == tuple(sorted(delays))  # growing pauses
    assert sum(delays) + 4 * busy_ms / 1000 == pytest.approx(60.0, abs=0.01)  # the attempts share the time
