"""The fpca stage end to end: basis, scores, figures and recording; selections; config errors; a sweep."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.artifacts.fpca import SCORES_FILE, read_basis
from pipeline.core.artifacts.normalized import read_normalized
from pipeline.core.io.files import read_table
from pipeline.core.motion.functional_pca import quadrature_weights
from pipeline.core.runs.rrlog import recording_entities
from pipeline.core.vocabulary.errors import DataError
from testkit.joint_curves import make_dataset, stage_context, write_joints_folder
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, run_as

ROOT = Path(__file__).resolve().parents[3]


def _prepare(tmp_path, extra=(), tasks=(1, 12, 22), subjects=3):
    cfg, ctx = stage_context(
        tmp_path, extra=[f"dataset.subjects={subjects}", f"dataset.tasks=[{','.join(map(str, tasks))}]", *extra]
    )
    write_joints_folder(make_dataset(subjects=subjects, tasks=tasks, reps=2), ctx)
    return cfg, run_as(cfg, ctx, "normalize")


def test_stage_writes_basis_scores_figures_and_recording(tmp_path) -> None:
    cfg, ctx = _prepare(tmp_path, extra=["fpca.n_components=5"])
    ctx = run_as(cfg, ctx, "fpca")
    out = ctx.processed_dir / "fpca" / "all"  # the alias of the newest basis of this selection
    basis = read_basis(out)
    assert basis.components.shape == (7, 5, 100)
    w = quadrature_weights(basis.t_norm)
    for j in range(7):
        assert_allclose((basis.components[j] * w) @ basis.components[j].T, np.eye(5), atol=1e-10)
    scores = read_table(out / SCORES_FILE).to_pandas()
    assert list(scores.columns) == ["subject", "task", "rep", "joint", "q_bar"] + [f"alpha_{i}" for i in range(1, 6)]
    assert len(scores) == 18 * 7
    # Rebuild a trial from the written files (eq. 5) and compare with the normalised one.
    normalized = read_normalized(ctx.stage_dir("normalize"))
    keys, curves = normalized.keys, normalized.curves
    row = scores[(scores.subject == keys[4][0]) & (scores.task == keys[4][1])
                 & (scores.rep == keys[4][2])].sort_values("joint")
    alpha = row[[f"alpha_{i}" for i in range(1, 6)]].to_numpy()
    rebuilt = row["q_bar"].to_numpy()[:, None] + basis.mean_rad + np.einsum("ji,jin->jn", alpha, basis.components)
    assert np.max(np.abs(rebuilt - curves[4].T)) < 0.05
    assert (ctx.run_dir / "fig4_explained_variance.png").stat().st_size > 10_000
    assert (ctx.run_dir / "fig5_components.png").stat().st_size > 10_000
    summary = json.loads((ctx.run_dir / "fpca_summary.json").read_text())
    assert_allclose(summary["explained_variance_ratio"]["mean"], basis.explained_variance_ratio.mean(axis=0))
    first = (out / "basis.parquet").read_bytes(), (out / SCORES_FILE).read_bytes()
    run_as(cfg, ctx, "fpca", force=True)  # recomputed from the same input: same bytes
    assert ((out / "basis.parquet").read_bytes(), (out / SCORES_FILE).read_bytes()) == first
    ents = recording_entities(ctx.run_dir / "fpca.rrd")
    assert "/fpca/all/variance/mean" in ents and "/fpca/all/basis/q1/S1" in ents
    assert "/fpca/all/contribution/q7/S5" in ents and any(e.startswith("/fpca/all/trials/s") for e in ents)


def test_selections_go_to_their_own_folders(tmp_path) -> None:
    cfg, ctx = _prepare(tmp_path, extra=["fpca.n_components=3", "dataset.task_class=transitive"])
    run_as(cfg, ctx, "fpca")
    scores = read_table(ctx.processed_dir / "fpca" / "class-transitive" / SCORES_FILE).to_pandas()
    assert set(scores.task) == {12}
    assert not (ctx.processed_dir / "fpca" / "all").exists()
    loso, _ = stage_context(
        tmp_path,
        extra=["dataset.subjects=3", "dataset.tasks=[1,12,22]", "fpca.n_components=3", "dataset.exclude_subjects=[2]",
               "rerun=off"],
    )
    run_as(loso, ctx, "fpca")
    scores = read_table(ctx.processed_dir / "fpca" / "excl-s02" / SCORES_FILE).to_pandas()
    assert set(scores.subject) == {1, 3} and len(scores) == 12 * 7


def test_selection_with_too_few_trials_fails_clearly(tmp_path) -> None:
    cfg, ctx = _prepare(tmp_path, extra=["dataset.task_class=transitive"])  # 6 trials, 8 components
    with pytest.raises(DataError, match="class-transitive.*6 normalised trial.*more trials than components"):
        run_as(cfg, ctx, "fpca")


@pytest.mark.parametrize(
    "override, match",
    [
        ("fpca.representation=fourier", "fpca.representation"),
        ("fpca.n_components=0", "fpca.n_components"),
        ("fpca.n_components=100", "fpca.n_components"),
        ("fpca.smoothing=-1", "fpca.smoothing"),
        ("dataset.task_class=gestures", "dataset.task_class"),
    ],
)
def test_bad_config_fails_at_start_up(override, match) -> None:
    with pytest.raises(STARTUP_ERRORS, match=match):
        check_start_up("fpca", [override])


@pytest.mark.slow
def test_a_multirun_sweep_gives_one_basis_per_class(tmp_path) -> None:
    """A real ``-m`` sweep (joblib launcher) over task classes writes separate folders."""
    tasks = "[1,2,12,13]"
    _prepare(tmp_path, tasks=(1, 2, 12, 13))
    cmd = [
        sys.executable, "-m", "pipeline", "-m", "+stage=fpca",
        "dataset.task_class=intransitive,transitive",
        "dataset.name=t", "dataset.subjects=3", f"dataset.tasks={tasks}",
        f"paths.raw={tmp_path / 'raw'}", f"paths.processed={tmp_path / 'processed'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}", "fpca.n_components=4", "rerun=off",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    folders = {p.name for p in (tmp_path / "processed" / "t" / "fpca").iterdir() if p.is_symlink()}  # the aliases
    assert folders == {"class-intransitive", "class-transitive"}
    tasks_in = {
        name: set(read_table(tmp_path / "processed" / "t" / "fpca" / name / SCORES_FILE).column("task").to_pylist())
        for name in folders
    }
    assert tasks_in == {"class-intransitive": {1, 2}, "class-transitive": {12, 13}}
    figs = sorted(str(p.parent) for p in (tmp_path / "sweep").rglob("fig4_explained_variance.png"))
    assert len(figs) == 2 and figs[0] != figs[1]  # each job's run folder has its own figures
    assert any("intransitive" in f for f in figs)
