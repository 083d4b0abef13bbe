"""Benchmark: this project's EKF (numba kernel) against biorbd's KalmanReconsMarkers.

Both identify the same trials of one synthetic dataset from the same
chest-frame markers and the same calibrated model (the benchmark writes the
chain and the markers as a ``.bioMod`` in a temporary folder and checks that
biorbd's forward kinematics matches ours). Prints, for one core (the process
pinned to CPU 0, one BLAS thread) and for all cores (joblib over trials /
subjects): frames per second of each, their ratio, and each one's RMSE
against the truth, per joint. The goal: at least 20x biorbd's frames per
second on one core, with an accuracy no worse.

What is timed: for this project, the per-trial initial fit (robust, several starts), the forward
filter and the RTS smoother, with the gate adapted to the data (a second pass only for trials
whose gate rises above ``identify.gate_mm``; ``identify.*`` defaults); for biorbd, its
``reconstructFrame`` loop (its own first-frame initialisation included).
Reading the markers and the chest-frame transform, shared by both, are not.

Usage: python benchmarks/bench_identify.py [--raw DIR] [--subjects 1 2] [--trials-per-subject 15]
       [--repeats 3] [--json PATH] [--keep]
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import itertools
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _common import print_table, timer, write_json

REPO = Path(__file__).resolve().parents[1]
SEGMENTS = ("UpperArm", "Forearm", "Hand")
ROTATIONS = ("yzx", "zy", "xz")  # ARM_MODEL.md: Ry Rz Rx | Rz Ry | Rx Rz
GOAL_RATIO = 20.0


def write_biomod(path: Path, chain, limits: np.ndarray, marker_names: tuple[str, ...]) -> Path:
    """The 7-DoF chain and its 16 markers as a biorbd model (metres)."""
    joints = ((0, 1, 2), (3, 4), (5, 6))
    parents = ("base", "UpperArm", "Forearm")
    offsets = (chain.shoulder_mm, (0.0, chain.l_ua_mm, 0.0), (0.0, chain.l_fa_mm, 0.0))
    lines = ["version 4", ""]
    for name, parent, offset, rot, idx in zip(SEGMENTS, parents, offsets, ROTATIONS, joints, strict=True):
        t = np.asarray(offset) / 1000.0
        lines += [f"segment {name}", f"    parent {parent}", f"    RT 0 0 0 xyz {t[0]:.12f} {t[1]:.12f} {t[2]:.12f}",
                  f"    rotations {rot}", "    rangesQ"]
        lines += [f"        {limits[i, 0]:.12f} {limits[i, 1]:.12f}" for i in idx]
        lines += ["endsegment", ""]
    for i, name in enumerate(marker_names):
        p = chain.local_mm[i] / 1000.0
        lines += [f"marker {name}", f"    parent {SEGMENTS[chain.segment[i]]}",
                  f"    position {p[0]:.12f} {p[1]:.12f} {p[2]:.12f}", "    technical 1", "endmarker", ""]
    path.write_text("\n".join(lines))
    return path


def biorbd_trial(biomod: str, markers_mm: np.ndarray, rate_hz: float) -> tuple[np.ndarray, float, float]:
    """biorbd's marker Kalman filter over one trial: (q (n, 7), seconds, seconds of its first frame)."""
    import biorbd

    model = biorbd.Model(biomod)
    kalman = biorbd.KalmanReconsMarkers(model, biorbd.KalmanParam(rate_hz))
    q = biorbd.GeneralizedCoordinates(model)
    qdot = biorbd.GeneralizedVelocity(model)
    qddot = biorbd.GeneralizedAcceleration(model)
    y = markers_mm / 1000.0
    out = np.empty((len(y), 7))
    start = timer()
    first = 0.0
    for k in range(len(y)):
        kalman.reconstructFrame(model, np.reshape(y[k], -1), q, qdot, qddot)
        out[k] = q.to_array()
        if k == 0:
            first = timer() - start
    return out, timer() - start, first


def ours_batch(markers_mm: np.ndarray, offsets: np.ndarray, chain, settings, initial_frames: int):
    """This project's identification of a batch of trials: (q (n, 7), seconds).

    ``settings`` is ``(IdentifyConfig, (lower, upper))``: the filter's options and D_q.
    """
    from pipeline.stages.identify.ekf import identify_batch, initial_states

    start = timer()
    options, limits = settings
    x0, _ = initial_states(markers_mm, offsets, chain, limits, initial_frames, restart_ratio=options.restart_ratio,
                           trim_mm=options.gate_mm, trim_sigmas=options.gate_sigmas)
    q = identify_batch(markers_mm, offsets, chain, options, limits, x0)[0].q_rad
    return q, timer() - start


def _ours_job(args):
    markers, offsets, chain, settings, n_init = args
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return ours_batch(markers, offsets, chain, settings, n_init)


def _biorbd_job(args):
    biomod, markers, rate = args
    return biorbd_trial(biomod, markers, rate)


def rmse_deg(q: np.ndarray, truth: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per-trial, per-joint RMSE (deg), shape (n_trials, 7)."""
    e = np.degrees(q - truth)
    return np.array([np.sqrt(np.mean(e[a:b] ** 2, axis=0)) for a, b in itertools.pairwise(offsets)])


def ensure_dataset(raw: str | None, work: Path) -> Path:
    """The raw dataset folder (``data/raw/<name>/<key>``): ``--raw`` or a small one generated with the synth stage."""
    if raw:
        return Path(raw)
    from pipeline import runner
    from pipeline.config import compose_config
    from pipeline.core.runs.context import RunContext

    cfg = compose_config([f"paths.root={REPO}", f"paths.raw={work / 'raw'}", f"paths.processed={work / 'processed'}",
                          "dataset.name=bench", "dataset.subjects=2", "dataset.reps=1", "rerun=off",
                          "compute.progress=false", "+stage=synth"])
    ctx = runner.run(cfg, RunContext.from_config(cfg, work / "run"))
    return ctx.raw_dir  # the keyed folder of these settings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--raw", default=None,
                        help="raw dataset folder, data/raw/<name>/<key> or data/raw/<name>/latest "
                             "(default: generate 2 subjects x 30 tasks x 1 rep)")
    parser.add_argument("--subjects", type=int, nargs="*", default=[1, 2], help="subjects to use")
    parser.add_argument("--trials-per-subject", type=int, default=15, help="trials per subject (spread over its tasks)")
    parser.add_argument("--repeats", type=int, default=3, help="timings repeated, best kept (ours)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-readme", action="store_true",
                        help="do not rewrite this script's section of benchmarks/README.md")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (generated data, outputs)")
    args = parser.parse_args()

    import pyarrow.parquet as pq
    from joblib import Parallel, delayed
    from threadpoolctl import threadpool_limits

    from pipeline.config import compose_config, resolve_config
    from pipeline.core.artifacts.raw import read_manifest
    from pipeline.core.markers.chain import MarkerChain
    from pipeline.core.markers.models import RigidSupportMarkerModel
    from pipeline.core.subjects.loading import load_subject
    from pipeline.stages.calibrate.calibration import calibrate_subject

    work = Path(tempfile.mkdtemp(prefix="bench-identify-"))
    if not args.keep:
        atexit.register(shutil.rmtree, work, True)  # generated data and outputs go with the run
    raw_dir = ensure_dataset(args.raw, work)
    manifest = read_manifest(raw_dir)
    cfg = resolve_config(compose_config([f"paths.root={REPO}"]))
    model = RigidSupportMarkerModel(hand_length_mm=float(cfg.arm.hand_length_mm))
    lower, upper = cfg.arm.limits_rad()
    settings = (cfg.identify, (lower, upper))
    rate = float(manifest["rate_hz"])
    truth_table = pq.read_table(raw_dir / "truth" / "joints.parquet",
                                filters=[("subject", "in", list(args.subjects))]).to_pandas()
    truth_by_key = {k: g.sort_values("frame")[[f"q{i}" for i in range(1, 8)]].to_numpy()
                    for k, g in truth_table.groupby(["subject", "task", "rep"])}

    # Same trials, same chest-frame markers, same calibrated model for both filters.
    batches = []
    for s in args.subjects:
        data = load_subject(raw_dir, s, manifest["tasks"], model, cfg.chest)
        with threadpool_limits(1):
            cal = calibrate_subject(data.markers_mm, model, model.nominal_params,
                                    np.asarray(cfg.calibrate.deviations()), lower, upper, cfg.calibrate,
                                    seed=int(cfg.seed) * 1000 + s)
        chain = MarkerChain.from_model(model, cal.params)
        n_pick = min(args.trials_per_subject, data.n_trials)
        pick = np.unique(np.linspace(0, data.n_trials - 1, n_pick).round().astype(int))
        markers = [data.markers_mm[data.trial(i)] for i in pick]
        keys = [data.keys[i] for i in pick]
        offsets = np.concatenate([[0], np.cumsum([len(m) for m in markers])])
        biomod = write_biomod(work / f"arm_s{s:02d}.bioMod", chain, np.stack([lower, upper], axis=1),
                              model.marker_names)
        batches.append({"subject": s, "chain": chain, "markers": markers, "stacked": np.concatenate(markers),
                        "offsets": offsets, "keys": keys, "truth": np.concatenate([truth_by_key[k] for k in keys]),
                        "biomod": str(biomod), "params": cal.params})
    n_frames = sum(len(b["stacked"]) for b in batches)
    n_trials = sum(len(b["keys"]) for b in batches)

    import biorbd

    # biorbd's forward kinematics must be ours (same chain, same markers).
    check_q = np.random.default_rng(0).uniform(lower, upper, (5, 7))
    bm = biorbd.Model(batches[0]["biomod"])
    fk_err = max(float(np.abs(np.array([m.to_array() for m in bm.markers(q)]) * 1000.0
                              - model.predict(q[None], batches[0]["params"])[0]).max()) for q in check_q)

    # ---- one core: pin this process to CPU 0, one BLAS thread
    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    with threadpool_limits(1):
        for b in batches:  # warm-up (numba kernels loaded from the cache)
            ours_batch(b["stacked"][: b["offsets"][1]], b["offsets"][:2], b["chain"], settings,
                       int(cfg.identify.initial_frames))
        ours_s = []
        for _ in range(args.repeats):
            total = 0.0
            q_ours = []
            for b in batches:
                q, dt = ours_batch(b["stacked"], b["offsets"], b["chain"], settings, int(cfg.identify.initial_frames))
                total += dt
                q_ours.append(q)
            ours_s.append(total)
        # the paper's forward filter alone (identify.smoother=false)
        forward = (dataclasses.replace(cfg.identify, smoother=False), (lower, upper))
        fwd_s = []
        for _ in range(args.repeats):
            total = 0.0
            q_fwd = []
            for b in batches:
                q, dt = ours_batch(b["stacked"], b["offsets"], b["chain"], forward, int(cfg.identify.initial_frames))
                total += dt
                q_fwd.append(q)
            fwd_s.append(total)
        bio_s = 0.0
        bio_first_s = 0.0
        q_bio = []
        for b in batches:
            qs = []
            for m in b["markers"]:
                q, dt, first = biorbd_trial(b["biomod"], m, rate)
                bio_s += dt
                bio_first_s += first
                qs.append(q)
            q_bio.append(np.concatenate(qs))
    os.sched_setaffinity(0, cpus)
    ours_1 = n_frames / min(ours_s)
    fwd_1 = n_frames / min(fwd_s)
    bio_1 = n_frames / bio_s
    bio_1_steady = (n_frames - n_trials) / (bio_s - bio_first_s)  # without its first-frame initialisations

    # ---- all cores: joblib processes (warm pool first). Our filter is so fast
    # that the trials are processed `ours_reps` times over, so that the pool's
    # dispatch overhead does not dominate; biorbd runs each trial once.
    n_cores = len(cpus)
    ours_reps = max(1, int(np.ceil(2.0 / min(ours_s))))
    chunks = []
    for b in batches:
        n = len(b["markers"])
        for part in np.array_split(np.arange(n), max(1, n_cores // len(batches))):
            if len(part) == 0:
                continue
            ms = [b["markers"][i] for i in part]
            chunks.append((np.concatenate(ms), np.concatenate([[0], np.cumsum([len(m) for m in ms])]), b["chain"],
                           settings, int(cfg.identify.initial_frames)))
    bio_jobs = [(b["biomod"], m, rate) for b in batches for m in b["markers"]]
    with Parallel(n_jobs=n_cores) as pool:
        pool(delayed(_ours_job)(c) for c in chunks)  # warm-up: start the workers, load the kernels
        start = timer()
        pool(delayed(_ours_job)(c) for _ in range(ours_reps) for c in chunks)
        ours_all = ours_reps * n_frames / (timer() - start)
        pool(delayed(_biorbd_job)(j) for j in bio_jobs[:n_cores])
        start = timer()
        pool(delayed(_biorbd_job)(j) for j in bio_jobs)
        bio_all = n_frames / (timer() - start)

    offsets_all = []
    base = 0
    for b in batches:
        offsets_all.extend((b["offsets"][:-1] + base).tolist())
        base += b["offsets"][-1]
    offsets_all = np.array(offsets_all + [base])
    truth = np.concatenate([b["truth"] for b in batches])
    r_ours = rmse_deg(np.concatenate(q_ours), truth, offsets_all)
    r_fwd = rmse_deg(np.concatenate(q_fwd), truth, offsets_all)
    r_bio = rmse_deg(np.concatenate(q_bio), truth, offsets_all)

    speed_rows = [
        {"filter": "this project (numba EKF + RTS)", "cores": 1, "frames_per_s": ours_1, "us_per_frame": 1e6 / ours_1},
        {"filter": "this project, forward filter only", "cores": 1, "frames_per_s": fwd_1, "us_per_frame": 1e6 / fwd_1},
        {"filter": "biorbd KalmanReconsMarkers", "cores": 1, "frames_per_s": bio_1, "us_per_frame": 1e6 / bio_1},
        {"filter": "ratio (ours / biorbd)", "cores": 1, "frames_per_s": ours_1 / bio_1, "us_per_frame": float("nan")},
        {"filter": "biorbd, first frames left out", "cores": 1, "frames_per_s": bio_1_steady,
         "us_per_frame": 1e6 / bio_1_steady},
        {"filter": "ratio (ours / biorbd, first frames left out)", "cores": 1, "frames_per_s": ours_1 / bio_1_steady,
         "us_per_frame": float("nan")},
        {"filter": "this project (numba EKF + RTS)", "cores": n_cores, "frames_per_s": ours_all,
         "us_per_frame": 1e6 / ours_all},
        {"filter": "biorbd KalmanReconsMarkers", "cores": n_cores, "frames_per_s": bio_all,
         "us_per_frame": 1e6 / bio_all},
        {"filter": "ratio (ours / biorbd)", "cores": n_cores, "frames_per_s": ours_all / bio_all,
         "us_per_frame": float("nan")},
    ]
    acc_rows = []
    for name, r in (("this project", r_ours), ("this project, forward only", r_fwd), ("biorbd", r_bio)):
        acc_rows.append({"filter": name, "stat": "median", **{f"q{j + 1}": float(np.median(r[:, j])) for j in range(7)},
                         "all": float(np.sqrt(np.mean(r**2)))})
        acc_rows.append({"filter": name, "stat": "p95",
                         **{f"q{j + 1}": float(np.percentile(r[:, j], 95)) for j in range(7)},
                         "all": float(np.percentile(r, 95))})
    print(f"\n{n_trials} trials, {n_frames} frames (subjects {args.subjects}) from {raw_dir}; "
          f"biorbd vs our forward kinematics: max {fk_err:.2e} mm")
    print_table(f"Speed (goal: ours >= {GOAL_RATIO:.0f}x biorbd on one core)", speed_rows)
    print_table("Per-trial RMSE against the truth (deg)", acc_rows)
    ratio = ours_1 / bio_1
    better = bool(np.all(np.median(r_ours, axis=0) <= np.median(r_bio, axis=0)))
    verdict = (f"one-core ratio {ratio:.1f}x (goal {GOAL_RATIO:.0f}x): {'met' if ratio >= GOAL_RATIO else 'NOT met'}; "
               f"median RMSE no worse than biorbd on every joint: {better}")
    print(f"\n{verdict}")
    from benchmarks._common import markdown_table, update_readme  # the figures into benchmarks/README.md

    update_readme("bench_identify", f"{n_trials} trials, {n_frames} frames (subjects {args.subjects}).\n\n"
                  + markdown_table(f"Speed (goal: ours >= {GOAL_RATIO:.0f}x biorbd on one core)", speed_rows) + "\n"
                  + markdown_table("Per-trial RMSE against the truth (deg)", acc_rows) + f"\n{verdict}\n",
                  skip=args.no_readme)
    write_json(args.json, {
        "n_trials": n_trials, "n_frames": n_frames, "subjects": args.subjects, "raw_dir": str(raw_dir),
        "fk_max_difference_mm": fk_err, "speed": speed_rows, "rmse_deg": acc_rows,
        "one_core_ratio": ratio, "one_core_ratio_biorbd_steady_state": ours_1 / bio_1_steady, "goal_ratio": GOAL_RATIO,
        "accuracy_no_worse": better,
        "settings": {"process_std_rad": list(cfg.identify.process_std_rad),
                     "measurement_std_mm": cfg.identify.measurement_std_mm,
                     "smoother": cfg.identify.smoother, "biorbd": "KalmanParam(frequency=rate) defaults"},
    })


if __name__ == "__main__":
    main()
