"""Shared pieces of the benchmark scripts: this checkout on the path, a process-tree memory sampler and output.

Output: :func:`print_table` prints a table, :func:`write_json` writes the
figures as JSON (``--json PATH``), and :func:`update_readme` rewrites the
script's own section of ``benchmarks/README.md`` (between
``<!-- bench:<name> -->`` and ``<!-- /bench:<name> -->``) with its tables
(:func:`markdown_table`), the date, the command, the commit and the machine
(skipped with ``--no-readme``).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shlex
import subprocess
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

#: The benchmarks' figures, one section per script (:func:`update_readme`).
README = Path(__file__).resolve().parent / "README.md"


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

    def __enter__(self) -> PeakMemory:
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
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for c in cells:
        print("  ".join(v.ljust(w) for v, w in zip(c, widths, strict=True)))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def markdown_table(title: str, rows: list[dict[str, Any]]) -> str:
    """Rows (same keys) as a Markdown table under a bold title line: what :func:`print_table` prints."""
    if not rows:
        return ""
    keys = list(rows[0])

    def cell(v: Any) -> str:
        return _fmt(v).replace("|", "\\|").replace("\n", " ")

    lines = [f"**{title}**", "", "| " + " | ".join(keys) + " |", "|" + "|".join("---" for _ in keys) + "|"]
    lines += ["| " + " | ".join(cell(r.get(k)) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def machine() -> str:
    """This machine in a line: processors available (what ``nproc`` prints), the CPU model, Python."""
    try:
        n_cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        n_cpus = os.cpu_count() or 0
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        model = names[0] if names else model
    except OSError:
        pass
    return f"{n_cpus} CPUs (`nproc`), {model}, Python {platform.python_version()}"


def _commit() -> str:
    """The checkout's commit, ``+ local changes`` when its tracked files differ from it (empty outside git)."""
    repo = README.parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head + (" + local changes" if dirty else "")


def update_readme(section: str, table: str, *, skip: bool = False, readme: Path = README) -> None:
    """Rewrite the section ``section`` of ``benchmarks/README.md`` with ``table`` (Markdown) and where it was measured.

    The section is what lies between ``<!-- bench:<section> -->`` and
    ``<!-- /bench:<section> -->``; the text around the markers (what the
    script measures, its targets) is left as it is. A section not in the
    file yet is added at its end. The new section opens with the date, the
    command line, the commit and the machine (:func:`machine`). ``skip``
    (the script's ``--no-readme``) leaves the file alone.
    """
    if skip:
        return
    command = " ".join(["python", _relative(sys.argv[0]), *map(shlex.quote, sys.argv[1:])])
    commit = _commit()
    stamp = (f"Measured {datetime.date.today().isoformat()} with `{command}`"
             + (f" at commit `{commit}`" if commit else "") + f"; machine: {machine()}.")
    begin, end = f"<!-- bench:{section} -->", f"<!-- /bench:{section} -->"
    block = f"{begin}\n{stamp}\n\n{table.strip()}\n\n{end}"
    text = readme.read_text() if readme.exists() else "# Benchmarks\n"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), flags=re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text, count=1)
    else:
        text = text.rstrip("\n") + f"\n\n## `{section}`\n\n{block}\n"
    tmp = readme.with_name(f".{readme.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    tmp.replace(readme)  # atomic: a reader sees the old file or the new one
    print(f"\nfigures written to {_relative(str(readme))} (section {section}; --no-readme to skip)")


def _relative(path: str) -> str:
    try:
        return str(Path(path).resolve().relative_to(README.parent.parent))
    except ValueError:
        return path


def write_json(path: str | None, payload: dict[str, Any]) -> None:
    """Write the figures as JSON when ``--json PATH`` was given."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(payload, indent=2, sort_keys=True, default=str) + "\n")


def timer() -> float:
    return time.perf_counter()
