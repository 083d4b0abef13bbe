"""Benchmark: the fPC planner against a CHOMP-style direct trajectory optimisation.

Plans the eight obstacle scenarios (T1-T4 x 1, 2 obstacles, placement
``on_free_path``: every obstacle sits on the free-motion path) with

(a) this planner (closed form + Algorithm 1, variant ``exact`` by default and
    ``penalty``, the paper's eq. 17, side by side), and
(b) the baseline of :mod:`benchmarks.chomp_baseline`: 100 waypoints x 7 joints,
    smoothness + the same obstacle cost, scipy L-BFGS-B, joint ranges as
    bounds, started from the same free motion;

and prints per scenario runtime, success (every obstacle cleared, start/goal
within 1e-3 rad, within the joint ranges), the smallest clearance
``min_i (m_i - R_i)`` and jerk (dimensionless jerk, and the paper-style jerk
norm, both from finite differences on the same 100-sample grid for both
methods), then the free-motion closed form's time per call. Goals: closed
form < 100 us/call; median obstacle scenario < 50 ms and >= 10x faster than
the baseline at equal or better success.

    .venv/bin/python benchmarks/bench_plan.py [--basis FOLDER] [--json PATH]

Without ``--basis`` it uses the stand-in basis of
:func:`testkit.demo_basis.demo_basis`; pass an fPCA folder
(``data/processed/<dataset>/fpca/all``) for the real one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _common  # noqa: F401  (this checkout first on sys.path)
import numpy as np
from chomp_baseline import chomp_baseline

from pipeline.config import Config
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.artifacts.fpca import read_basis
from pipeline.core.motion.humanlike import finite_difference_derivatives, human_likeness
from pipeline.core.motion.trajectory import BasisInterpolant, resolve_window
from pipeline.stages.plan.experiment import plan_scenario, planner_geometry
from pipeline.stages.plan.free_motion import closed_form
from pipeline.stages.plan.obstacles import ObstacleField, min_distances
from pipeline.stages.plan.scenarios import load_scenarios

ROOT = Path(__file__).resolve().parents[1]

N_WAYPOINTS = 100


def _jsonable(o):
    """numpy scalars -> Python scalars for json.dumps."""
    return o.item() if hasattr(o, "item") else str(o)


def jerk_figures(t: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(log dimensionless jerk, paper-style jerk norm in rad) by finite differences on ``t``."""
    v, j = finite_difference_derivatives(t, q)
    hl = human_likeness(t, v, j)
    return hl.log_dimensionless_jerk, hl.jerk_norm_rad


def check(q_dense, q0, qf, geometry: ArmGeometry, lim: np.ndarray, endpoint_tol_rad: float, centres,
          radii) -> tuple[bool, float]:
    """Success (cleared, endpoints, ranges ``lim`` (7, 2) rad) and the smallest clearance (mm) of a dense trajectory."""
    d = min_distances(q_dense, geometry, centres)
    within = bool(np.all((q_dense >= lim[:, 0] - 1e-9) & (q_dense <= lim[:, 1] + 1e-9)))
    err = max(np.abs(q_dense[0] - q0).max(), np.abs(q_dense[-1] - qf).max())
    ok = bool(np.all(d > radii)) and err <= endpoint_tol_rad and within
    return ok, float(np.min(d - radii))


def upsample(t: np.ndarray, q: np.ndarray, factor: int = 5) -> np.ndarray:
    """Linear interpolation of waypoints (what a controller would track between them)."""
    tt = np.linspace(t[0], t[-1], (t.size - 1) * factor + 1)
    return np.column_stack([np.interp(tt, t, q[:, j]) for j in range(q.shape[1])])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="fPC planner vs CHOMP-style baseline")
    parser.add_argument("--basis", help="fPCA folder with basis.parquet (default: stand-in demo basis)")
    parser.add_argument("--json", help="write the figures as JSON to this path")
    parser.add_argument("--repeat", type=int, default=3, help="planner runs per scenario (median time)")
    parser.add_argument("--calls", type=int, default=20000, help="closed-form calls timed")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    args = parser.parse_args(argv)

    cfg = Config()  # the default options, as a default run has them
    settings = cfg.plan
    geometry = planner_geometry(settings, cfg.arm)
    limits = np.asarray(cfg.arm.joint_limits_rad, dtype=float)
    if args.basis:
        basis = read_basis(Path(args.basis))
        basis_label = args.basis
    else:
        from testkit.demo_basis import demo_basis

        basis = demo_basis()
        basis_label = "demo_basis() (stand-in, PCA of synthetic minimum-jerk curves)"
    # As the stage: plan.basis_window and plan.time_warp.
    window = resolve_window(settings.window(), basis, settings.time_warp)
    interp = BasisInterpolant.from_basis(basis, window, warp=settings.time_warp)
    basis_label += f", window [{window[0]:.3f}, {window[1]:.3f}], {interp.warp} time map"
    data = load_scenarios(ROOT / "conf/plan/paper.yaml")

    # Warm-up: numba compilation/cache load is not part of a plan's runtime.
    plan_scenario(settings, geometry, limits, cfg.seed, interp, data, "T1", 1, "on_free_path", ["exact"])

    rows = []
    t_grid = np.linspace(0.0, settings.duration_s, N_WAYPOINTS)
    for task in ("T1", "T2", "T3", "T4"):
        for n_obs in (1, 2):
            times = {"exact": [], "penalty": []}
            outcome = None
            for _ in range(args.repeat):
                outcome = plan_scenario(settings, geometry, limits, cfg.seed, interp, data, task, n_obs, "on_free_path",
                                        ["exact", "penalty"])
                for v in outcome.variants:
                    times[v.variant].append(v.row.runtime_s)
            q0, qf = data.poses[task]
            centres, radii = outcome.spheres_mm[:, :3], outcome.spheres_mm[:, 3]
            entry = {"scenario": f"{task}/{n_obs} obs"}
            for v in outcome.variants:
                q = v.trajectory.positions(t_grid)
                ok, margin = check(v.trajectory.positions(np.linspace(0, settings.duration_s, 500)), q0, qf,
                                   geometry, limits, settings.endpoint_tol_rad, centres, radii)
                ldlj, jn = jerk_figures(t_grid, q)
                entry[v.variant] = {"runtime_s": float(np.median(times[v.variant])), "success": ok,
                                    "min_clearance_mm": margin, "ldlj": ldlj, "jerk_norm_rad": jn,
                                    "M": int(v.row.M)}
            field = ObstacleField.from_config(centres, radii, settings)
            base = chomp_baseline(outcome.free.positions(t_grid), field, geometry,
                                  duration_s=settings.duration_s, rho=settings.rho, joint_limits=limits)
            ok, margin = check(upsample(base.time_s, base.q), q0, qf, geometry, limits, settings.endpoint_tol_rad,
                               centres, radii)
            ldlj, jn = jerk_figures(base.time_s, base.q)
            entry["baseline"] = {"runtime_s": base.runtime_s, "success": ok, "min_clearance_mm": margin,
                                 "ldlj": ldlj, "jerk_norm_rad": jn, "iterations": base.n_iterations}
            rows.append(entry)

    # Closed form per call.
    e = interp.evaluate(np.array([0.0, 1.0]))
    e0, e1 = e[:, :, 0], e[:, :, 1]
    q0, qf = data.poses["T1"]
    closed_form(q0, qf, e0, e1, min_delta=settings.min_delta)
    start = time.perf_counter()
    for _ in range(args.calls):
        closed_form(q0, qf, e0, e1, min_delta=settings.min_delta)
    cf_us = (time.perf_counter() - start) / args.calls * 1e6

    methods = ("exact", "penalty", "baseline")
    hdr = f"{'scenario':<12}" + "".join(f" | {m:^44}" for m in methods)
    sub = f"{'':<12}" + " | {:>9} {:>4} {:>9} {:>7} {:>9}".format("ms", "ok", "clear mm", "LDLJ", "jerk rad") * 3
    print(f"basis: {basis_label}\n")
    print(hdr)
    print(sub)
    print("-" * len(sub))
    for r in rows:
        line = f"{r['scenario']:<12}"
        for m in methods:
            x = r[m]
            line += " | {:>9.1f} {:>4} {:>9.1f} {:>7.2f} {:>9.2e}".format(
                1e3 * x["runtime_s"], "yes" if x["success"] else "NO", x["min_clearance_mm"], x["ldlj"],
                x["jerk_norm_rad"])
        print(line)
    summary = {}
    for m in methods:
        rt = np.array([r[m]["runtime_s"] for r in rows])
        summary[m] = {"median_runtime_s": float(np.median(rt)), "max_runtime_s": float(rt.max()),
                      "successes": int(sum(r[m]["success"] for r in rows)), "scenarios": len(rows)}
    print()
    base_med = summary["baseline"]["median_runtime_s"]
    for m in methods:
        s = summary[m]
        speed = base_med / s["median_runtime_s"]
        s["speedup_vs_baseline"] = float(speed)
        print(f"{m:<9} median {1e3 * s['median_runtime_s']:8.1f} ms  max {1e3 * s['max_runtime_s']:8.1f} ms  "
              f"success {s['successes']}/{s['scenarios']}  speed-up vs baseline {speed:6.1f}x")
    print(f"\nclosed-form free motion: {cf_us:.1f} us per call (goal < 100 us)")
    for m in ("exact", "penalty"):
        s = summary[m]
        goal = (s["median_runtime_s"] < 0.05 and s["speedup_vs_baseline"] >= 10
                and s["successes"] >= summary["baseline"]["successes"])
        print(f"goal (median < 50 ms, >= 10x baseline, success >= baseline) for {m}: {'met' if goal else 'NOT met'}")
    print("(timings on a shared, loaded machine; rerun for clean figures)")
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    scenario_rows = [{"scenario": r["scenario"], **{f"{m} {k}": v for m in methods for k, v in (
        ("ms", 1e3 * r[m]["runtime_s"]), ("ok", "yes" if r[m]["success"] else "NO"),
        ("clear mm", r[m]["min_clearance_mm"]), ("jerk rad", f"{r[m]['jerk_norm_rad']:.2e}"))}} for r in rows]
    summary_rows = [{"method": m, "median ms": 1e3 * s["median_runtime_s"], "max ms": 1e3 * s["max_runtime_s"],
                     "success": f"{s['successes']}/{s['scenarios']}", "speed-up vs baseline": s["speedup_vs_baseline"]}
                    for m, s in summary.items()]
    update_readme("bench_plan", f"Basis: {basis_label}.\n\n" + markdown_table("per scenario", scenario_rows) + "\n"
                  + markdown_table("summary (goal: median < 50 ms, >= 10x baseline, success >= baseline)", summary_rows)
                  + f"\nclosed-form free motion: {cf_us:.1f} us per call (goal < 100 us)\n", skip=args.no_readme)
    if args.json:
        Path(args.json).write_text(json.dumps({"basis": basis_label, "scenarios": rows, "summary": summary,
                                               "closed_form_us_per_call": cf_us}, indent=2, default=_jsonable))
    return 0


if __name__ == "__main__":
    sys.exit(main())
