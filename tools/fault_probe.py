"""Fault probe: the cache and its repair paths tried as a hostile user would, from the command line.

Each case runs ``python -m pipeline ...`` (or ``python -m pipeline.runs ...``)
in its own folder under a temporary work folder, on a small synthetic dataset
(2 subjects x tasks 1, 12 x 2 reps) computed once up to normalize and copied
for each case, and prints one table row: case, expected, observed, pass/fail.
The exit status is 1 if any row fails.

Usage: python tools/fault_probe.py [--keep DIR] [--only CASE ...] [--list]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipeline.core.vocabulary.tasks import TASKS
from testkit.faults import (
    children_once_up,
    communicate_store_locked,
    flip_bytes,
    runs_created,
    sha256,
    survivors_of_killing,
)

REPO = Path(__file__).resolve().parents[1]
UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"
SELECTION = ["dataset.name=tiny", "dataset.subjects=2", "dataset.tasks=[1,12]", "dataset.reps=2"]
COMMON = ["compute.progress=false", "compute.n_jobs=1", "tracking.enabled=false"]


@dataclass
class Row:
    case: str
    expected: str
    observed: str
    ok: bool


@dataclass
class Done:
    code: int
    out: str  # stdout + stderr
    log: str  # the run folder's pipeline.log, if any


class Work:
    """The work folder: a base store computed once, and a fresh copy of it for each case."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.base = root / "base"
        self.n = 0

    def cli(self, args: list[str], run_dir: Path | None = None, module: str = "pipeline",
            timeout: float = 900) -> Done:
        extra = [f"hydra.run.dir={run_dir}"] if run_dir is not None and module == "pipeline" else []
        proc = subprocess.run([sys.executable, "-m", module, *args, *extra], cwd=REPO, capture_output=True,
                              text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)})
        log = run_dir / "pipeline.log" if run_dir is not None else None
        return Done(proc.returncode, proc.stdout + proc.stderr,
                    log.read_text() if log is not None and log.exists() else "")

    def paths(self, root: Path) -> list[str]:
        return [f"paths.raw={root / 'raw'}", f"paths.processed={root / 'processed'}"]

    def pipeline(self, root: Path, stage: str, *extra: str, name: str | None = None) -> Done:
        self.n += 1
        run_dir = root / "runs" / f"{self.n:02d}-{name or stage.strip('[]').replace(',', '-')}"
        return self.cli([f"+stage={stage}", *self.paths(root), *SELECTION, *COMMON, *extra], run_dir)

    def make_base(self) -> None:
        if (self.base / "done").exists():
            return
        shutil.rmtree(self.base, ignore_errors=True)
        done = self.pipeline(self.base, "[synth,calibrate,identify,normalize]", name="base")
        if done.code != 0:
            raise SystemExit(f"the base run failed:\n{done.out[-3000:]}")
        (self.base / "done").write_text("")

    def copy(self, case: str) -> Path:
        dest = self.root / case
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        for part in ("raw", "processed"):
            shutil.copytree(self.base / part, dest / part, symlinks=True)
        return dest

    @staticmethod
    def stage_dir(root: Path, stage: str) -> Path:
        """The keyed folder the stage's alias points to."""
        alias = root / "raw" / "tiny" / "latest" if stage == "synth" else root / "processed" / "tiny" / stage / "all"
        return alias.resolve()


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ""


def short(text: str, n: int = 110) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


def error_lines(done: Done) -> list[str]:
    return [line for line in done.out.splitlines() if "[ERROR]" in line or line.startswith("error")]


# --- the cases ---------------------------------------------------------------------------------------------


def _flipped_normalized(w: Work, case: str) -> tuple[Path, Path, str]:
    root = w.copy(case)
    path = w.stage_dir(root, "normalize") / "normalized.parquet"
    original = sha256(path)
    flip_bytes(path, 16)
    return root, path, original


def case_flip_rerun(w: Work) -> Row:
    root, path, original = _flipped_normalized(w, "flip-rerun")
    done = w.pipeline(root, "normalize")
    named = "normalized.parquet: checksum xxh3_128:" in done.log and ", found xxh3_128:" in done.log
    fixed = sha256(path) == original
    cached = "stage normalize: cached" in done.log
    return Row("16 bytes flipped in normalized.parquet, +stage=normalize",
               "exit 0, recomputed, log names file/expected/found, SHA-256 back",
               f"exit {done.code}, named={named}, cached={cached}, sha256 back={fixed}",
               done.code == 0 and named and fixed and not cached)


def _forced(w: Work, case: str, override: str) -> Row:
    root, path, original = _flipped_normalized(w, case)
    done = w.pipeline(root, "normalize", override)
    fixed = sha256(path) == original
    left = [p.name for p in path.parent.parent.iterdir() if p.name.startswith(".")]
    return Row(f"16 bytes flipped, +stage=normalize {override}",
               "exit 0, file fixed (SHA-256 back), nothing left aside",
               f"exit {done.code}, sha256 back={fixed}, hidden left={left}", done.code == 0 and fixed and not left)


def case_flip_force(w: Work) -> Row:
    return _forced(w, "flip-force", "cache.force=[normalize]")


def case_flip_disabled(w: Work) -> Row:
    return _forced(w, "flip-disabled", "cache.enabled=false")


def case_bit_joints(w: Work) -> Row:
    root = w.copy("bit-joints")
    partition = w.stage_dir(root, "identify") / "joints" / "subject-02.parquet"
    original = sha256(partition)
    data = bytearray(partition.read_bytes())
    data[len(data) // 2] ^= 0x04
    partition.write_bytes(bytes(data))
    first = w.pipeline(root, "normalize", "cache.force=[normalize]")
    detected = first.code != 0 and "subject-02.parquet: checksum" in first.out
    repaired = w.pipeline(root, "identify")
    again = w.pipeline(root, "normalize", "cache.force=[normalize]")
    fixed = sha256(partition) == original
    return Row("1 bit flipped in joints/subject-02.parquet, normalize (forced)",
               "normalize refused naming the file; +stage=identify repairs; normalize then runs",
               f"normalize exit {first.code} ({short(last_line(first.out), 70)}); identify exit {repaired.code}, "
               f"sha256 back={fixed}; normalize exit {again.code}",
               detected and repaired.code == 0 and fixed and again.code == 0)


def case_manifest_deleted(w: Work) -> Row:
    root = w.copy("manifest-deleted")
    folder = w.stage_dir(root, "calibrate")
    manifests = sorted(folder.glob("*manifest*.json"))
    if not manifests:
        return Row("manifest deleted, +stage=calibrate", "recomputed", f"no manifest file in {folder}", False)
    manifest = manifests[0]
    text = manifest.read_text()
    manifest.unlink()
    done = w.pipeline(root, "calibrate")
    cached = "stage calibrate: cached" in done.log
    back = manifest.exists() and json.loads(manifest.read_text()) == json.loads(text)
    return Row(f"{manifest.name} deleted, +stage=calibrate", "exit 0, recomputed (not cached), manifest back",
               f"exit {done.code}, cached={cached}, manifest back={back}", done.code == 0 and not cached and back)


def case_raw_damaged(w: Work) -> Row:
    root = w.copy("raw-damaged")
    shutil.rmtree(w.stage_dir(root, "calibrate"))
    markers = w.stage_dir(root, "synth") / "markers.parquet"
    flip_bytes(markers, 64)
    failed = w.pipeline(root, "calibrate")
    synth = w.pipeline(root, "synth")
    again = w.pipeline(root, "calibrate")
    resumed_failure = "already done" in again.log and again.code != 0
    return Row("raw markers damaged: calibrate; synth; calibrate",
               "calibrate fails, synth regenerates, calibrate then succeeds (no failure resumed)",
               f"calibrate exit {failed.code}; synth exit {synth.code}; calibrate exit {again.code}"
               f"{' (resumed the failure)' if resumed_failure else ''}",
               failed.code != 0 and synth.code == 0 and again.code == 0)


def case_cut_c3d(w: Work) -> Row:
    folder = w.root / "cut-c3d"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    script = f"""
import numpy as np
from pipeline.stages.synth.formats import write_c3d, read_recording
from testkit.c3d_files import to_integer
rng = np.random.default_rng(7)
markers = np.array([[150.0, -280.0, 1350.0], [180.0, -150.0, 1100.0]]) + rng.normal(0, 30, (400, 2, 3))
write_c3d({str(folder / 'f.c3d')!r}, 100.0, ("A", "B"), markers)
data = to_integer(open({str(folder / 'f.c3d')!r}, 'rb').read())
start = (int(np.frombuffer(data, '<u2', 1, 16)[0]) - 1) * 512
open({str(folder / 'cut.c3d')!r}, 'wb').write(data[: start + 300 * 2 * 4 * 2 + 5])
print('frames', read_recording({str(folder / 'cut.c3d')!r}).markers_mm.shape[0])
"""
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    out = proc.stdout + proc.stderr
    ok = proc.returncode != 0 and "truncated" in out and "cut.c3d" in out
    return Row("integer C3D cut at frame 300 of 400 (ezc3d path), read_recording",
               "error naming the file and the counts", f"exit {proc.returncode}: {short(last_line(out), 90)}", ok)


def case_kill_main(w: Work) -> Row:
    root = w.root / "kill-main"
    shutil.rmtree(root, ignore_errors=True)
    cmd = [sys.executable, "-m", "pipeline", "+stage=synth", *w.paths(root), "dataset.name=k", "dataset.subjects=8",
           "dataset.tasks=[1,12]", "dataset.reps=2", "compute.n_jobs=2", "compute.progress=false",
           "tracking.enabled=false", "rerun=off", f"hydra.run.dir={root / 'run'}"]
    run = subprocess.Popen(cmd, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        children = children_once_up(run, 180.0)
        if not children:
            return Row("kill -9 of the main pid during synth (n_jobs=2)", "no worker left after 10 s",
                       "no worker started", False)
        left = survivors_of_killing(run, children)
        return Row("kill -9 of the main pid during synth (n_jobs=2)", "no worker left after 10 s",
                   f"{len(children)} children, {len(left)} alive after 10 s", not left)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(run.pid, signal.SIGKILL)  # the session this probe made for the run


def _tracked(root: Path, db: Path, *stages: str) -> list[str]:
    return [f"+stage={','.join(stages) if len(stages) == 1 else '[' + ','.join(stages) + ']'}", *_paths(root),
            "dataset.name=m", "dataset.subjects=[1,2]", "dataset.tasks=[1]", "dataset.reps=1",
            "compute.progress=false", "compute.n_jobs=1", "rerun=off", f"tracking.uri=sqlite:///{db}",
            "tracking.lock_timeout_s=1"]


def _paths(root: Path) -> list[str]:
    return [f"paths.raw={root / 'raw'}", f"paths.processed={root / 'processed'}"]


def case_mlflow_killed(w: Work) -> Row:
    root = w.root / "mlflow-killed"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    db = root / "mlflow.db"
    first = w.cli(_tracked(root, db, "synth"), root / "run-0")  # the store made (a fresh one takes its time)
    if first.code != 0:
        return Row("a run killed (-9) in calibrate", "-", f"a first tracked run failed: {short(last_line(first.out))}",
                   False)
    run = subprocess.Popen([sys.executable, "-m", "pipeline", *_tracked(root, db, "synth", "calibrate"),
                            "dataset.subjects=4", f"hydra.run.dir={root / 'run-1'}"], cwd=REPO,
                           env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        # Killed once calibrate has started (the MLflow run is opened before synth).
        log = root / "run-1" / "pipeline.log"
        deadline = time.monotonic() + 300
        while run.poll() is None and time.monotonic() < deadline and (
                runs_created(db) < 2 or not log.exists() or "stage calibrate: per-subject" not in log.read_text()):
            time.sleep(0.1)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(run.pid, signal.SIGKILL)
        run.wait()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(run.pid, signal.SIGKILL)
    with sqlite3.connect(db) as read:
        before = [r[0] for r in read.execute("SELECT status FROM runs ORDER BY start_time")][1:]
    done = w.cli(_tracked(root, db, "synth"), root / "run-2")
    with sqlite3.connect(db) as read:
        statuses = [r[0] for r in read.execute("SELECT status FROM runs ORDER BY start_time")][1:]
    stage = "during" if log.exists() and "stage calibrate: output key" not in log.read_text() else "after"
    return Row("a run killed (-9) in calibrate; the next run starts on the same store",
               "the killed run is KILLED", f"killed {stage} calibrate; before {before}; after: {statuses} "
               f"(next run exit {done.code})",
               before == ["RUNNING"] and statuses[:1] == ["KILLED"] and done.code == 0)


def case_mlflow_locked(w: Work) -> Row:
    root = w.root / "mlflow-locked"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    db = root / "mlflow.db"
    # Stages that outlast MLflow's import in the helper process, which creates the run (communicate_store_locked).
    longer = ["dataset.subjects=6", f"dataset.tasks=[{','.join(map(str, TASKS))}]", "dataset.reps=2"]
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *_tracked(root, db, "synth", "calibrate", "identify"),
                             *longer, f"hydra.run.dir={root / 'run'}"],
                            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, locked = communicate_store_locked(proc, db)
    errors = [line for line in out.splitlines() if "[ERROR]" in line]
    one = len(errors) == 1 and "[SQL" not in out
    return Row("MLflow store locked once the run exists, to the end", "exit non-zero, one error line, no SQL dump",
               f"exit {proc.returncode}, {len(errors)} error line(s): {short(errors[-1] if errors else '-', 70)}",
               locked and proc.returncode != 0 and one)


def _refused(w: Work, case: str, override: str, check: Callable[[Path], bool]) -> Row:
    root = w.root / case
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    done = w.cli(["+stage=synth", *w.paths(root), *SELECTION, *COMMON, override], root / "run")
    nothing = check(root)
    return Row(f"+stage=synth {override}", "refused at start-up (non-zero, one line naming the key), nothing written",
               f"exit {done.code}: {short(last_line(done.out), 80)}; nothing written={nothing}",
               done.code != 0 and nothing and "dataset." in last_line(done.out))


def case_name_dotdot(w: Work) -> Row:
    return _refused(w, "name-dotdot", "dataset.name=..", lambda root: not (root / "raw").exists())


def case_subject_float(w: Work) -> Row:
    return _refused(w, "subject-float", "dataset.subjects=[1.5]", lambda root: not (root / "raw").exists())


def case_rerun_off(w: Work) -> Row:
    root = w.copy("rerun-off")
    done = w.pipeline(root, "[synth,calibrate,identify,normalize]", "rerun=off")
    stamped = [str(p) for p in (root / "processed").rglob(".stamped")] + [str(p) for p in
                                                                         (root / "raw").rglob(".stamped")]
    cached = done.log.count(": cached, key")
    return Row("rerun=off on outputs recorded by another run", "exit 0, all cached, no .stamped written",
               f"exit {done.code}, {cached} cached, .stamped: {len(stamped)}", done.code == 0 and not stamped
               and cached == 4)


def case_smax(w: Work) -> Row:
    root = w.root / "smax"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    done = w.cli(["+stage=all", *w.paths(root), *SELECTION, *COMMON, "fpca.n_components=3", "plan.smax=4"],
                 root / "run")
    line = last_line(done.out)
    return Row("+stage=all fpca.n_components=3 plan.smax=4", "refused at start-up, nothing computed",
               f"exit {done.code}: {short(line, 80)}; raw written={(root / 'raw').exists()}",
               done.code != 0 and "plan.smax" in line and not (root / "raw").exists())


def _blank_marker(path: Path, marker: str) -> None:
    """A Vicon Trajectories CSV with the marker's three columns emptied in every frame."""
    with open(path, newline="", encoding="utf-8-sig") as handle:
        rows = list(csv.reader(handle))
    names = rows[2]
    col = next(i for i, name in enumerate(names) if name.split(":")[-1] == marker)
    for row in rows[5:]:
        if row and row[0].strip().isdigit():
            for i in range(col, col + 3):
                if i < len(row):
                    row[i] = ""
    with open(path, "w", newline="", encoding="utf-8") as handle:
        csv.writer(handle).writerows(rows)


def case_sternum(w: Work) -> Row:
    case = "sternum-missing"
    if not UE_ADL.exists():
        return Row("STRN missing in every frame of one recorded trial", "rejected with the reason",
                   f"skipped: {UE_ADL} absent", False)
    root = w.root / case
    shutil.rmtree(root, ignore_errors=True)
    recorded = root / "recorded" / "ADL002"
    recorded.mkdir(parents=True)
    for name in ("ADL002_static.csv", "ADL002FR1.csv", "ADL002FR2.csv", "ADL002DR1.csv", "ADL002DR2.csv"):
        shutil.copy(UE_ADL / "ADL002" / name, recorded / name)
    _blank_marker(recorded / "ADL002FR1.csv", "STRN")
    common = [*w.paths(root), "dataset=ue_adl", "dataset.name=rec", f"dataset.recorded_dir={root / 'recorded'}",
              "dataset.subjects=[2]", "dataset.tasks=[9,12]", "dataset.reps=2", *COMMON, "rerun=off"]
    done = w.cli(["+stage=[synth,calibrate,identify]", *common], root / "run")
    reasons = []
    for stage in ("calibrate", "identify"):
        for table in (root / "processed" / "rec" / stage).glob(f"*/{stage}_rejected.parquet"):
            import pyarrow.parquet as pq

            reasons += [f"{stage}: {r['key']}: {r['reason'][:60]}" for r in pq.read_table(table).to_pylist()]
    named = any("s02/t09/r1" in r and "STRN" in r for r in reasons)
    cal = any(r.startswith("calibrate: s02/t09/r1") and "STRN" in r for r in reasons)
    return Row("STRN missing in every frame of ADL002FR1 (recorded), synth..identify",
               "trial rejected naming STRN (identify, and calibrate's table)",
               f"exit {done.code}; {short('; '.join(reasons) or last_line(done.out), 95)}; calibrate row={cal}",
               done.code == 0 and named and cal)


def case_verify(w: Work) -> Row:
    root = w.copy("verify")
    clean = w.cli(["verify", str(root / "raw"), str(root / "processed")], module="pipeline.runs")
    damaged = w.stage_dir(root, "identify") / "joints" / "subject-01.parquet"
    flip_bytes(damaged, 1)
    done = w.cli(["verify", str(root / "raw"), str(root / "processed")], module="pipeline.runs")
    listed = str(damaged) in done.out and "DAMAGED" in done.out
    return Row("runs verify on a clean store, then one byte flipped in a joints partition",
               "clean: exit 0; damaged: exit 1 listing the file",
               f"clean exit {clean.code}; damaged exit {done.code}, listed={listed}",
               clean.code == 0 and done.code == 1 and listed)


def case_gc(w: Work) -> Row:
    root = w.copy("gc")
    other = w.pipeline(root, "normalize", "normalize.n_samples=50", name="normalize-50")
    if other.code != 0:
        return Row("runs gc", "lists old keys and stamped copies", f"normalize.n_samples=50 failed: "
                   f"{short(last_line(other.out))}", False)
    old = Path(json.loads((root / "runs" / f"{w.n:02d}-normalize-50" / "outputs.json").read_text())
               ["normalize"]["folder"])
    # Back to the default settings (the alias moves back): a run of normalize alone reuses the output the base
    # run recorded, and stamps its recording with this run's recording id beside it.
    stamp = w.pipeline(root, "normalize", name="normalize-again")
    stamped = list((root / "processed").rglob(".stamped"))
    runs = root / "no-runs"
    runs.mkdir()
    done = w.cli(["gc", str(root / "raw"), str(root / "processed"), "--runs", str(runs)], module="pipeline.runs")
    lines = done.out.splitlines()
    lists_old = any(line.rstrip().endswith(str(old)) for line in lines)
    lists_stamped = bool(stamped) and any(line.rstrip().endswith(str(stamped[0])) for line in lines)
    has_bytes = all(any(u in line for u in (" B ", "KiB", "MiB")) for line in lines if str(root) in line)
    return Row("runs gc after a normalize.n_samples=50 run and a default one",
               "exit 0, lists the old key and the stamped copies, each with its bytes",
               f"exit {done.code}, old key listed={lists_old}, stamped made={len(stamped)} (exit {stamp.code}) "
               f"listed={lists_stamped}, bytes={has_bytes}",
               done.code == 0 and lists_old and lists_stamped and has_bytes)


CASES: dict[str, Callable[[Work], Row]] = {
    "flip-rerun": case_flip_rerun, "flip-force": case_flip_force, "flip-disabled": case_flip_disabled,
    "bit-joints": case_bit_joints, "manifest-deleted": case_manifest_deleted, "raw-damaged": case_raw_damaged,
    "cut-c3d": case_cut_c3d, "kill-main": case_kill_main, "mlflow-killed": case_mlflow_killed,
    "mlflow-locked": case_mlflow_locked, "name-dotdot": case_name_dotdot, "subject-float": case_subject_float,
    "rerun-off": case_rerun_off, "smax": case_smax, "sternum": case_sternum, "verify": case_verify, "gc": case_gc,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", default=None, help="work in this folder and keep it (the base store is reused)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these cases")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    args = parser.parse_args()
    if args.list:
        print("\n".join(CASES))
        return 0
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="fault-probe-"))
    root.mkdir(parents=True, exist_ok=True)
    work = Work(root)
    rows: list[Row] = []
    try:
        work.make_base()
        for name in args.only or CASES:
            start = time.perf_counter()
            try:
                row = CASES[name](work)
            except Exception as exc:  # a probe that broke is a failed row, not a stopped probe
                row = Row(name, "-", f"probe error: {short(repr(exc))}", False)
            rows.append(row)
            print(f"[{time.perf_counter() - start:5.0f} s] {'pass' if row.ok else 'FAIL'} {name}", file=sys.stderr,
                  flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print("| case | expected | observed | result |\n|---|---|---|---|")
    for row in rows:
        print(f"| {row.case} | {row.expected} | {row.observed} | {'pass' if row.ok else 'FAIL'} |")
    print(f"\n{sum(r.ok for r in rows)} of {len(rows)} pass")
    return 0 if all(r.ok for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
