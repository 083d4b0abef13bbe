"""Benchmark: time normalisation (eq. 4) and per-joint fPCA of the full default dataset.

Runs on the joint trajectories of the default dataset (33 subjects x 30
tasks x 3 reps = 2970 trials x 7 joints): the identify stage's ``joints/``
folder if it exists, else the synth stage's ``truth/joints.parquet`` (say
which with ``--joints``). Prints, side by side:

* the affine normalisation of all trials (eq. 4, this project) and, on the
  same curves, scikit-fda's ``LeastSquaresShiftRegistration`` (shift only,
  one joint at a time, per task: the nearest library baseline), each with
  the within-task RMS spread that remains after alignment (lower is better;
  "duration only" is the plain linear map of each trial onto [0, 1]);
* the fPCA of the 7 joints, and the whole normalize + fpca stages end to end
  (read, fit, write, figures, Rerun), against their goals (affine
  normalisation < 5 s, whole stage < 15 s).

Usage: python benchmarks/bench_fpca.py [--joints PATH] [--raw DIR] [--json PATH]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from _common import PeakMemory, print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
TARGET_NORMALIZE_S = 5.0
TARGET_STAGE_S = 15.0


def _default_joints(raw_root: Path, processed_root: Path) -> Path:
    """The default settings' identified joint angles, else the true ones of their raw dataset (both keyed folders)."""
    from pipeline import runner
    from pipeline.config import compose_config, resolve_config
    from pipeline.core.runs.context import RunContext

    paths = [f"paths.root={REPO}", f"paths.raw={raw_root}", f"paths.processed={processed_root}"]
    cfg = resolve_config(compose_config(paths))
    ctx = RunContext.from_config(cfg, ".")
    ctx = runner.with_outputs(ctx, runner.stage_outputs(cfg, ctx, ["identify"]))
    for candidate in (ctx.stage_dir("identify") / "joints", ctx.raw_dir / "truth" / "joints.parquet"):
        if candidate.exists():
            return candidate
    raise SystemExit(
        "no joint trajectories of the default dataset: run `python -m pipeline +stage=synth` "
        "(and identify), or pass --joints PATH"
    )


def within_task_rms(keys: list[tuple[int, int, int]], curves: np.ndarray) -> float:
    """RMS distance (rad) of each aligned trial to its task's mean curve, over all samples and joints.

    Each trial's own time-averaged posture is removed first, so the figure
    measures timing/shape agreement, not posture offsets.
    """
    tasks = np.array([k[1] for k in keys])
    centred = curves - curves.mean(axis=1, keepdims=True)
    sq = 0.0
    for t in np.unique(tasks):
        block = centred[tasks == t]
        sq += np.sum((block - block.mean(axis=0)) ** 2)
    return float(np.sqrt(sq / centred.size))


def shift_registration(keys, linear: np.ndarray, t_norm: np.ndarray) -> np.ndarray:
    """scikit-fda least-squares shift registration, per task and joint."""
    import skfda
    from skfda.preprocessing.registration import LeastSquaresShiftRegistration

    out = np.empty_like(linear)
    tasks = np.array([k[1] for k in keys])
    for t in np.unique(tasks):
        idx = np.flatnonzero(tasks == t)
        for j in range(linear.shape[2]):
            fd = skfda.FDataGrid(linear[idx, :, j], t_norm, extrapolation="bounds")
            out[idx, :, j] = LeastSquaresShiftRegistration().fit_transform(fd).data_matrix[..., 0]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--joints", default=None, help="joints/ folder or joints.parquet of the default dataset")
    parser.add_argument("--raw", default=str(REPO / "data" / "raw"), help="raw datasets root (manifest, truth)")
    parser.add_argument("--processed", default=str(REPO / "data" / "processed"), help="processed root")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    args = parser.parse_args()

    import pyarrow.parquet as pq

    from pipeline import runner
    from pipeline.config import compose_config, resolve_config
    from pipeline.core.artifacts.joints import write_joints_table
    from pipeline.core.artifacts.rejections import Rejections
    from pipeline.core.motion.functional_pca import fit_all_joints
    from pipeline.core.runs.context import RunContext
    from pipeline.stages.normalize.joint_trials import JointTrial, clean_trial, split_trials
    from pipeline.stages.normalize.time_warping import PaddedTrials, apply_affine_warps, normalize_trials

    joints = Path(args.joints) if args.joints else _default_joints(Path(args.raw), Path(args.processed))
    work = Path(tempfile.mkdtemp(prefix="bench-fpca-"))
    try:
        processed = work / "processed"
        cfg = resolve_config(compose_config(
            [f"paths.root={REPO}", f"paths.raw={args.raw}", f"paths.processed={processed}", "+stage=normalize",
             "cache.enabled=false"]
        ))
        ctx = RunContext.from_config(cfg, work / "run")
        # The joint angles as the identify stage's output for these settings (copied outside the timings).
        identify = runner.stage_outputs(cfg, ctx, ["normalize"])["identify"]
        with identify.writing() as tmp:
            write_joints_table(tmp, pq.read_table(joints))
        opts = cfg.normalize

        start = timer()
        table = pq.read_table(identify.folder / "joints")
        raw = split_trials(table)
        rej = Rejections("normalize")
        trials = []
        for key, time_s, q in raw:
            tr = clean_trial(key, time_s, q, min_frames=opts.min_frames, max_gap_frames=opts.max_gap_frames,
                             flat_tol_rad=opts.flat_tol_rad)
            if isinstance(tr, JointTrial):
                trials.append(tr)
            else:
                rej.add(*tr)
        t_read = timer() - start

        start = timer()
        result = normalize_trials(trials, opts)
        t_affine = timer() - start
        for r in result.rejected:
            rej.add(*r)

        # The same curves, duration-normalised only (S = d_i / d_ref... here d_i / 1: onto [0, 1]).
        by_key = {tr.key: tr for tr in trials}
        kept = [by_key[k] for k in result.keys]
        padded = PaddedTrials.from_list([tr.q_rad for tr in kept], np.array([tr.dt_s for tr in kept]))
        dur = padded.duration_s
        linear = apply_affine_warps(padded, dur, np.zeros(len(kept)), np.ones(len(kept)), result.t_norm)
        start = timer()
        shifted = shift_registration(result.keys, linear, result.t_norm)
        t_shift = timer() - start

        start = timer()
        fits = fit_all_joints(result.t_norm, result.curves, cfg.fpca)
        t_fpca = timer() - start
        evr = np.stack([f.explained_variance_ratio for f in fits])

        # Whole stages, as the command line runs them (default config, rerun sample, not from the cache).
        fpca_cfg = resolve_config(compose_config(
            [f"paths.root={REPO}", f"paths.raw={args.raw}", f"paths.processed={processed}", "+stage=fpca",
             "cache.enabled=false"]
        ))
        with PeakMemory() as memory:
            start = timer()
            runner.run(cfg, ctx)
            t_norm_stage = timer() - start
            start = timer()
            runner.run(fpca_cfg, ctx)
            t_fpca_stage = timer() - start
    finally:
        shutil.rmtree(work, ignore_errors=True)

    n = len(result.keys)

    def row(step: str, method: str, seconds: float | str = "", rms: float | str = "", goal: str = "") -> dict[str, Any]:
        return {"step": step, "method": method, "seconds": seconds, "within-task RMS (rad)": rms, "goal": goal}

    def against(target_s: float, seconds: float) -> str:
        return f"< {target_s:g} s: {'met' if seconds < target_s else 'NOT met'}"

    t_stages = t_norm_stage + t_fpca_stage
    rows = [
        row("read + check trials", "pyarrow + joint_trials", t_read),
        row("time alignment", "duration only (linear onto [0,1])", rms=within_task_rms(result.keys, linear)),
        row("time alignment", "eq. 4 affine S,T (this project)", t_affine, within_task_rms(result.keys, result.curves),
            against(TARGET_NORMALIZE_S, t_affine)),
        row("time alignment", "skfda LeastSquaresShiftRegistration (per task, per joint)", t_shift,
            within_task_rms(result.keys, shifted), "baseline"),
        row("fPCA, 7 joints", f"skfda FPCA grid, s_max={cfg.fpca.n_components}", t_fpca),
        row("normalize stage", "end to end", t_norm_stage),
        row("fpca stage", "end to end (+ figures, rrd)", t_fpca_stage),
        row("normalize + fpca stages", "end to end", t_stages, goal=against(TARGET_STAGE_S, t_stages)),
    ]
    print(f"joints: {joints}  ({len(raw)} trials read, {n} normalised, {len(rej)} rejected {rej.counts()})")
    print_table("Normalisation and fPCA of the default dataset", rows)
    cum = np.cumsum(evr.mean(axis=0))
    var_rows = [
        {"components": k, "mean explained (%)": 100 * evr[:, :k].sum(axis=1).mean(),
         "sd over joints (%)": 100 * evr[:, :k].sum(axis=1).std(), "min joint (%)": 100 * evr[:, :k].sum(axis=1).min(),
         "paper": {3: "> 80 %", 4: "~ 85 %"}.get(k, "")}
        for k in range(1, 5)
    ]
    print_table("Cumulative explained variance (first k fPCs, over the 7 joints)", var_rows)
    print(f"\npeak memory of the two stages: {memory.peak_bytes / 2**30:.2f} GiB")
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_fpca", f"{n} trials normalised, {len(rej)} rejected.\n\n"
                  + markdown_table("Normalisation and fPCA of the default dataset", rows) + "\n"
                  + markdown_table("Cumulative explained variance (first k fPCs, over the 7 joints)", var_rows)
                  + f"\npeak memory of the two stages: {memory.peak_bytes / 2**30:.2f} GiB\n", skip=args.no_readme)
    write_json(
        args.json,
        {
            "joints": str(joints),
            "n_trials": n,
            "rejected": rej.counts(),
            "seconds": {"read": t_read, "affine": t_affine, "lstsq_shift_baseline": t_shift, "fpca": t_fpca,
                        "normalize_stage": t_norm_stage, "fpca_stage": t_fpca_stage},
            "within_task_rms_rad": {"duration_only": within_task_rms(result.keys, linear),
                                    "affine": within_task_rms(result.keys, result.curves),
                                    "lstsq_shift": within_task_rms(result.keys, shifted)},
            "explained_variance_ratio": evr.tolist(),
            "cumulative_mean": cum.tolist(),
            "peak_memory_gib": memory.peak_bytes / 2**30,
            "goals": {"affine_s": TARGET_NORMALIZE_S, "stage_s": TARGET_STAGE_S},
        },
    )


if __name__ == "__main__":
    main()
