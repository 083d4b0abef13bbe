"""Shared pieces of the benchmark scripts: this checkout on the path, a process-tree memory sampler and output."""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

#: The checkout these scripts belong to.
REPO = Path(__file__).resolve().parents[1]

# The one change of sys.path of the benchmarks. A script runs as ``python benchmarks/bench_x.py``, so Python
# puts benchmarks/ on the path (which is how the scripts import this module, as ``_common``, before pipeline
# and testkit), not the checkout. The editable install provides ``pipeline`` and ``testkit``, but from the
# checkout it was made from, and ``testkit`` only once reinstalled after it joined the package list; putting
# this checkout first makes a benchmark run the code next to it (a second checkout or worktree, an install
# older than testkit): the install's import finder comes after the path's. Ruff's import order keeps
# ``_common`` ahead of pipeline and testkit (it sorts it with the third-party modules).
sys.path.insert(0, str(REPO))


def _tree_rss_bytes(root: int) -> int:
    """Resident memory of a process and all its descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    page = os.sysconf("SC_PAGE_SIZE")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/statm") as f:
                rss[int(entry)] = int(f.read().split()[1]) * page
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry))
    total, stack = 0, [root]
    while stack:
        pid = stack.pop()
        total += rss.get(pid, 0)
        stack.extend(children.get(pid, []))
    return total


class PeakMemory:
    """Context manager sampling the peak resident memory of this process tree.

    With ``keep_samples`` every sample is kept in :attr:`samples` as
    ``(time.time(), bytes)``, to attribute peaks to what ran when.
    """

    def __init__(self, interval_s: float = 0.05, keep_samples: bool = False) -> None:
        self.interval_s = interval_s
        self.peak_bytes = 0
        self.keep_samples = keep_samples
        self.samples: list[tuple[float, int]] = []
        self._stop = threading.Event()

    def _run(self) -> None:
        pid = os.getpid()
        while not self._stop.is_set():
            rss = _tree_rss_bytes(pid)
            self.peak_bytes = max(self.peak_bytes, rss)
            if self.keep_samples:
                self.samples.append((time.time(), rss))
            self._stop.wait(self.interval_s)

    def __enter__(self) -> "PeakMemory":
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_bytes = max(self.peak_bytes, _tree_rss_bytes(os.getpid()))


def print_table(title: str, rows: list[dict[str, Any]]) -> None:
    """Print rows (same keys) as an aligned text table."""
    if not rows:
        return
    keys = list(rows[0])
    cells = [[_fmt(r.get(k)) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    print(f"\n{title}")
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    print("  ".join("-" * w for w in widths))
    for c in cells:
        print("  ".join(v.ljust(w) for v, w in zip(c, widths)))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def write_json(path: str | None, payload: dict[str, Any]) -> None:
    """Write the figures as JSON when ``--json PATH`` was given."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(payload, indent=2, sort_keys=True, default=str) + "\n")


def timer() -> float:
    return time.perf_counter()
