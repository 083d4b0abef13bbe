"""kill -9 at random points of +stage=all, then the same command again.

The outputs of an uninterrupted run, no temporaries.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from testkit.pipeline_helpers import REPO

SMALL = ["dataset.name=small", "dataset.subjects=2", "dataset.tasks=[1,6,12]", "dataset.reps=2", "rerun=off",
         "plan.task=T1", "plan.placement=on_free_path", "plan.variant=exact", "compute.progress=false",
         "tracking.enabled=false"]


def _command(root: Path) -> list[str]:
    return [sys.executable, "-m", "pipeline", "+stage=all", f"paths.raw={root / 'raw'}",
            f"paths.processed={root / 'processed'}", f"hydra.run.dir={root / 'run'}", *SMALL]


def _digest(root: Path) -> dict[str, str]:
    """Hash of every data file (the stages' run files, e.g. timings in plan's report, are left out)."""
    out = {}
    for path in sorted(p for p in (root / "raw").rglob("*") if p.is_file()) + \
            sorted(p for p in (root / "processed").rglob("*") if p.is_file() and not p.is_symlink()):
        rel = path.relative_to(root)
        if "run" in rel.parts:
            continue
        out[str(rel)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@pytest.mark.slow
def test_kill_at_random_points_then_rerun_gives_the_uninterrupted_outputs(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    reference = tmp_path / "reference"
    start = time.perf_counter()
    subprocess.run(_command(reference), cwd=REPO, env=env, check=True, capture_output=True)
    duration = time.perf_counter() - start
    expected = _digest(reference)
    assert any("fpca" in k for k in expected) and any(k.endswith("calibration.parquet") for k in expected)
    rng = np.random.default_rng(20261216)
    for i, at in enumerate(rng.uniform(0.3, 0.9 * duration, size=10)):
        root = tmp_path / f"killed-{i}"
        proc = subprocess.Popen(_command(root), cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(at)
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its worker processes
        proc.wait()
        again = subprocess.run(_command(root), cwd=REPO, env=env, capture_output=True, text=True)
        assert again.returncode == 0, (at, again.stderr[-2000:])
        assert _digest(root) == expected, f"killed after {at:.1f} s"
        left = list(root.rglob(".tmp-*"))
        assert not left, (at, left)
