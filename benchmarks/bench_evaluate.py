"""Benchmark: time per motion of the evaluation's learned methods, fpca_map beside promp.

Builds once (outside the per-motion timings) the ``fpca_map`` Gaussian prior
(Ledoit-Wolf over the training scores) and the conditioning matrices, and a
ProMP from training segments; then generates motions between random start
and goal poses at ``--samples`` sample times and prints, per motion (median
and 95th percentile over ``--motions`` motions): ``fpca_map`` on a repeated
sample grid (the basis design cached, the evaluation's case: one grid per
trial and several poses), ``fpca_map`` on a new grid each call (the basis
re-evaluated), ``promp`` conditioning alone (two ``condition_position``
calls) and ``promp`` conditioning plus its mean trajectory. Target:
``fpca_map`` < 1 ms per motion once the prior is built.

    .venv/bin/python benchmarks/bench_evaluate.py [--basis FOLDER] [--stage] [--json PATH]

``--stage`` also times the whole ``evaluate`` stage on the default dataset
(``python -m pipeline +stage=evaluate cache.force=[evaluate]`` in a
subprocess, after the stages it reads have made its inputs; target < 60 s),
and prints its own per-phase log line beside it. ``--dataset ue_adl`` times it
on the recorded default instead (the nine shipped participants, leave one
subject out, every method; target < 120 s on 2 cores). ``--baseline REV``
times the same stage at the commit ``REV`` too (checked out in a temporary git
worktree, run with this interpreter, under the same data roots), right after,
and prints both side by side. Each output key holds a hash of the code that
made it, so the baseline first makes (or finds cached) its own upstream
outputs from the same recordings; only the evaluate run is timed.

Without ``--basis`` it uses the stand-in basis of
:func:`testkit.demo_basis.demo_basis` (8 components) with random
correlated scores; ``--basis data/processed/<dataset>/fpca/all`` reads a real
basis and its ``scores.parquet``. The ProMP is learned from minimum-jerk
segments between random poses (what it learns from does not change its
conditioning time). ``fpca_map_personal`` is timed per motion with its person
prior made from two own repetitions each time (projection, offset posterior,
conditioning matrices, a new grid); the per-motion timings run on one BLAS
thread, as the stage's fold workers do.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import print_table, timer, write_json

from pipeline.core.motion.trajectory import BasisInterpolant
from pipeline.stages.evaluate.methods import (
    FpcaMap,
    PersonalFpca,
    ProMPMethod,
    fit_person_covariances,
    fit_score_prior,
    score_vectors,
)
from testkit.demo_basis import demo_basis

ROOT = Path(__file__).resolve().parents[1]

Q0 = np.array([-0.31, -0.58, -0.8, 0.47, -1.23, 0.22, 0.65])
Q1 = np.array([-0.33, 0.34, -0.39, 0.44, -0.69, 0.36, 0.15])


def _stats(times_s: list[float]) -> tuple[float, float]:
    a = 1e6 * np.asarray(times_s)
    return float(np.median(a)), float(np.percentile(a, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--basis", default=None, help="an fPCA folder (basis.parquet, scores.parquet)")
    parser.add_argument("--motions", type=int, default=500)
    parser.add_argument("--samples", type=int, default=150)
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    parser.add_argument("--stage", action="store_true", help="also time the evaluate stage on the default dataset")
    parser.add_argument("--dataset", default=None, help="with --stage: time it on this dataset config (ue_adl)")
    parser.add_argument("--baseline", default=None, metavar="REV",
                        help="with --stage: also time the stage at this commit, under the same data roots")
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    if args.basis:
        from pipeline.core.artifacts.fpca import read_basis, read_scores

        basis = read_basis(Path(args.basis))
        sc = read_scores(Path(args.basis))
        q_bar, alpha = sc.q_bar, sc.alpha
    else:
        basis = demo_basis(s_max=8)
        n, d = 600, 7 * (1 + basis.n_components)
        mix = rng.normal(size=(d, d)) * 0.05 + np.diag(rng.uniform(0.1, 0.4, d))
        z = (rng.normal(size=(n, d)) @ mix.T).reshape(n, 7, -1)
        q_bar, alpha = z[:, :, 0], z[:, :, 1:]
    values = BasisInterpolant.from_basis(basis, warp="linear").evaluate

    start = timer()
    prior = fit_score_prior(q_bar, alpha)
    fpca = FpcaMap(prior, values)
    t_build_fpca = timer() - start

    segs = []
    for _ in range(60):
        t = np.linspace(0.0, 1.0, 100)
        h = t**3 * (10 - 15 * t + 6 * t**2)
        a, b = Q0 + rng.normal(0, 0.1, 7), Q1 + rng.normal(0, 0.1, 7)
        segs.append((t, a + np.outer(h, b - a) + np.outer(np.sin(np.pi * t), rng.normal(0, 0.05, 7))))
    start = timer()
    promp = ProMPMethod.from_segments(segs)
    t_build_promp = timer() - start

    from threadpoolctl import threadpool_limits

    # One BLAS thread, as in the stage's fold workers: a thread pool on these small solves only
    # oversubscribes a shared machine.
    threadpool_limits(1)
    poses = [(Q0 + rng.normal(0, 0.2, 7), Q1 + rng.normal(0, 0.2, 7)) for _ in range(args.motions)]
    grid = np.linspace(0.0, 1.2, args.samples)
    # fpca_map_personal: the training trials as 30 people of 20 repetitions; each motion's person
    # prior from k = 2 own repetitions' curves (projected onto the basis), then conditioned.
    people = np.repeat(np.arange(q_bar.shape[0] // 20 + 1), 20)[: q_bar.shape[0]]
    personal = PersonalFpca(fit_person_covariances(score_vectors(q_bar, alpha), people), basis, fpca)
    own_curves = np.stack([basis.mean_rad.T + 0.01 * rng.normal(size=basis.mean_rad.T.shape) for _ in range(2)])
    timings: dict[str, list[float]] = {k: [] for k in ("fpca_map", "fpca_map_new_grid", "fpca_map_personal",
                                                       "promp_condition", "promp")}
    worst = {"fpca_map": 0.0, "promp": 0.0, "fpca_map_personal": 0.0}
    fresh = FpcaMap(prior, values)  # its own instance, so it does not evict the other's cached design
    fpca.generate(Q0, Q1, 1.2, grid)  # warm the design cache and the BLAS
    for q0, q1 in poses:
        s = timer()
        q = fpca.generate(q0, q1, 1.2, grid)
        timings["fpca_map"].append(timer() - s)
        worst["fpca_map"] = max(worst["fpca_map"], np.abs(q[0] - q0).max(), np.abs(q[-1] - q1).max())
        new = grid.copy()  # same length and ends, other interior times: the basis is re-evaluated
        new[1:-1] += rng.uniform(-0.1, 0.1, grid.size - 2) * (grid[1] - grid[0])
        s = timer()
        fresh.generate(q0, q1, 1.2, new)
        timings["fpca_map_new_grid"].append(timer() - s)
        s = timer()
        q = personal.for_person(own_curves).generate(q0, q1, 1.2, grid)
        timings["fpca_map_personal"].append(timer() - s)
        worst["fpca_map_personal"] = max(worst["fpca_map_personal"], np.abs(q[0] - q0).max(), np.abs(q[-1] - q1).max())
        s = timer()
        promp.condition(q0, q1)
        timings["promp_condition"].append(timer() - s)
        s = timer()
        q = promp.generate(q0, q1, 1.2, grid)
        timings["promp"].append(timer() - s)
        worst["promp"] = max(worst["promp"], np.abs(q[0] - q0).max(), np.abs(q[-1] - q1).max())

    rows = []
    for name, label, build, err in (
        ("fpca_map", "fpca_map (grid cached)", t_build_fpca, worst["fpca_map"]),
        ("fpca_map_new_grid", "fpca_map (new grid)", t_build_fpca, worst["fpca_map"]),
        ("fpca_map_personal", "fpca_map_personal k=2 (person prior + new grid)", t_build_fpca,
         worst["fpca_map_personal"]),
        ("promp_condition", "promp condition only", t_build_promp, float("nan")),
        ("promp", "promp condition + mean", t_build_promp, worst["promp"]),
    ):
        med, p95 = _stats(timings[name])
        rows.append({"method": label, "median_us": med, "p95_us": p95, "build_ms": 1e3 * build,
                     "max_endpoint_err_rad": err})
    dim = 7 * (1 + prior.n_components)
    title = (f"per motion: {args.motions} motions x {args.samples} samples; prior d = {dim}, "
             f"{prior.n_trials} trials, shrinkage {prior.shrinkage:.3g}; ProMP 7 x {promp.n_weights_per_dim} "
             f"weights, {len(segs)} segments, noise {promp.noise_std_rad:g} rad")
    print_table(title, rows)
    target_ok = all(r["median_us"] < 1000.0 for r in rows[:3])
    verdict = f"target fpca_map and fpca_map_personal < 1 ms per motion: {'met' if target_ok else 'NOT met'}"
    print(f"\n{verdict}")
    stage = time_stage(args.dataset, args.baseline) if args.stage else None
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    stage_md = "" if stage is None else "\n" + markdown_table(stage["title"], stage["rows"]) \
        + "".join(f"\n- {line}" for line in stage["phases"]) + "\n"
    update_readme("bench_evaluate", f"Basis: {args.basis or 'the stand-in demo basis'}.\n\n"
                  + markdown_table(title, rows) + f"\n{verdict}\n" + stage_md, skip=args.no_readme)
    write_json(args.json, {"rows": rows, "target_met": target_ok, "dim": dim, "samples": args.samples, "stage": stage})


#: Budget of the whole evaluate stage (s) per dataset config: the synthetic default, the recorded default.
STAGE_BUDGET_S = {None: 60.0, "ue_adl": 120.0}


def _run(cmd: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    """``cmd`` in ``cwd``; on a non-zero exit, its output is printed before the error."""
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        print(done.stdout + done.stderr, file=sys.stderr)
        done.check_returncode()
    return done


def _stage_wall(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> tuple[float, list[str]]:
    """Wall time (s) of one forced ``+stage=evaluate`` run and its per-phase log lines."""
    start = time.perf_counter()
    done = _run(cmd + ["+stage=evaluate", "cache.force=[evaluate]"], cwd, env)
    wall = time.perf_counter() - start
    log = done.stderr + done.stdout
    phases = re.findall(r"evaluate: (read and cut.*)", log) + re.findall(r"evaluate: (\d+ motions scored.*?) in", log)
    return wall, phases


def time_stage(dataset: str | None = None, baseline: str | None = None) -> dict:
    """Wall time of ``+stage=evaluate`` (forced) on the default dataset or ``dataset=<name>``, its inputs made
    first; with ``baseline`` (a commit) the same at that commit under the same data roots (``paths.raw``,
    ``.processed``), its own upstream outputs made first (their keys hold the code's hash)."""
    cmd = [sys.executable, "-m", "pipeline", "tracking.enabled=false", "compute.progress=false"]
    if dataset:
        cmd.append(f"dataset={dataset}")
    # The stages evaluate reads (cached when present).
    upstream = ["+stage=[synth,calibrate,identify]"]
    _run(cmd + upstream, ROOT)
    wall, phases = _stage_wall(cmd, ROOT)
    budget = STAGE_BUDGET_S.get(dataset, 60.0)
    title = (f"the evaluate stage on {'dataset=' + dataset if dataset else 'the default dataset'} "
             "(python -m pipeline +stage=evaluate, forced)")
    rows = [{"code": "this commit", "wall time incl. start-up (s)": round(wall, 1), "target": f"< {budget:.0f} s",
             "met": wall < budget}]
    if baseline:
        with tempfile.TemporaryDirectory() as tmp:
            tree = Path(tmp) / "baseline"
            _run(["git", "worktree", "add", "--detach", str(tree), baseline], ROOT)
            try:
                paths = [f"paths.raw={ROOT / 'data/raw'}", f"paths.processed={ROOT / 'data/processed'}",
                         f"paths.shared={(ROOT / '../shared').resolve()}"]
                env = {**os.environ, "PYTHONPATH": str(tree)}
                _run(cmd + paths + upstream, tree, env)
                base_wall, base_phases = _stage_wall(cmd + paths, tree, env)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False,
                               capture_output=True)
        rows.append({"code": f"baseline {baseline}", "wall time incl. start-up (s)": round(base_wall, 1),
                     "target": f"< {budget:.0f} s", "met": base_wall < budget})
        phases = [f"this commit: {p}" for p in phases] + [f"baseline {baseline}: {p}" for p in base_phases]
    print_table(title, rows)
    for line in phases:
        print("  " + line)
    return {"wall_s": wall, "target_met": wall < budget, "phases": phases, "title": title, "budget_s": budget,
            "rows": rows}


if __name__ == "__main__":
    main()
