"""The normalize stage: joints/ folder in, normalized.parquet and rejections out."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.core.artifacts.joints import joints_partitions
from pipeline.core.artifacts.normalized import NORMALIZED_SCHEMA, normalized_path, read_normalized
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.io.files import read_table
from pipeline.core.runs.rrlog import recording_entities
from pipeline.core.vocabulary.errors import MissingInputError, StageFailed
from pipeline.runner import run as run_stages
from pipeline.stages.normalize import stage as normalize
from pipeline.stages.normalize.joint_trials import Rejected, clean_trial, split_trials
from pipeline.stages.normalize.time_warping import normalize_trials
from testkit.joint_curves import make_dataset, stage_context, write_joints_folder
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, run_as

REJECTED_FILE = rejected_file("normalize")


def _read(processed_dir):
    """(keys, t_norm, curves) of the normalize stage's output."""
    n = read_normalized(processed_dir)
    return n.keys, n.t_norm, n.curves


def _with_bad_trials(table: pa.Table) -> pa.Table:
    """Append a too-short trial (s9 t1 r1) and a flat one (s9 t12 r1)."""
    n_short, n_flat = 10, 200
    short = {
        "subject": np.full(n_short, 9, np.int16), "task": np.full(n_short, 1, np.int8),
        "rep": np.full(n_short, 1, np.int8),
        "frame": np.arange(n_short, dtype=np.int32), "time_s": np.arange(n_short) / 100.0,
        **{f"q{j}": np.linspace(0, 0.5, n_short) for j in range(1, 8)},
    }
    flat = {
        "subject": np.full(n_flat, 9, np.int16), "task": np.full(n_flat, 12, np.int8),
        "rep": np.full(n_flat, 1, np.int8),
        "frame": np.arange(n_flat, dtype=np.int32), "time_s": np.arange(n_flat) / 100.0,
        **{f"q{j}": np.full(n_flat, 0.1 * j) for j in range(1, 8)},
    }
    return pa.concat_tables([table, pa.table(short, schema=table.schema), pa.table(flat, schema=table.schema)])


@pytest.fixture
def dataset(tmp_path):
    cfg, ctx = stage_context(tmp_path)
    table = _with_bad_trials(make_dataset(subjects=3, tasks=(1, 12), reps=2, nan_trials=((2, 12, 1),)))
    write_joints_folder(table, ctx)
    return cfg, ctx


def test_stage_writes_normalized_trials_and_rejections(dataset) -> None:
    cfg, ctx = dataset
    ctx = run_stages(cfg, ctx)
    out = read_table(normalized_path(ctx.stage_dir("normalize")))
    assert out.schema.equals(NORMALIZED_SCHEMA)
    keys, t_norm, curves = _read(ctx.stage_dir("normalize"))
    assert len(keys) == 3 * 2 * 2 - 1  # the NaN trial is out
    assert (2, 12, 1) not in keys and (9, 1, 1) not in keys
    assert_allclose(t_norm, np.linspace(0, 1, 100))
    assert curves.shape == (11, 100, 7) and np.all(np.isfinite(curves))
    df = out.to_pandas()
    per_trial = df.groupby(["subject", "task", "rep"])[["stretch", "shift_s"]].nunique()
    assert (per_trial == 1).all().all()  # one warp per trial
    assert (df["stretch"] > 0).all()
    rej = read_table(ctx.stage_dir("normalize") / REJECTED_FILE).to_pandas()
    reasons = {(r.subject, r.task, r.rep): r.reason for r in rej.itertuples()}
    assert reasons == {(2, 12, 1): "nan_samples", (9, 1, 1): "too_short", (9, 12, 1): "flat"}
    assert rej.loc[rej.reason == "nan_samples", "detail"].iloc[0].startswith("trial s02 t12 r1")
    # The reference trial maps onto itself.
    summary = __import__("json").loads((ctx.run_dir / "normalize_summary.json").read_text())
    assert summary["movement_warp"] == []  # every eq. 4 fit had its interior minimum
    refs = [tuple(k) for k in summary["references"].values()]
    ref_rows = df.set_index(["subject", "task", "rep"]).loc[refs]
    assert_allclose(ref_rows["stretch"], 1.0, atol=1e-6)
    assert_allclose(ref_rows["shift_s"], 0.0, atol=1e-6)
    ents = recording_entities(ctx.run_dir / "normalize.rrd")
    assert (any(e.startswith("/normalize/normalized/s") for e in ents)
            and any(e.startswith("/normalize/raw/s") for e in ents))
    assert any(e.startswith("/normalize/reference/task-01") for e in ents)


def test_same_input_gives_identical_bytes(dataset, tmp_path) -> None:
    cfg, ctx = dataset
    ctx = run_stages(cfg, ctx)
    first = (normalized_path(ctx.stage_dir("normalize"))).read_bytes()
    run_as(cfg, ctx, "normalize", force=True)  # recomputed, not read from the cache
    assert (normalized_path(ctx.stage_dir("normalize"))).read_bytes() == first


def test_streamed_subject_by_subject_the_output_is_that_of_all_trials_at_once(tmp_path, monkeypatch) -> None:
    """Batches of a few subjects (here 2 trials' worth: every subject its own batch) give normalize_trials' bits."""
    cfg, ctx = stage_context(tmp_path)
    table = make_dataset(subjects=5, tasks=(1, 12), reps=2, nan_trials=((2, 12, 1),))
    write_joints_folder(table, ctx)
    monkeypatch.setattr(normalize, "BATCH_TRIALS", 2)
    ctx = run_stages(cfg, ctx)
    trials = []
    for key, time_s, q in split_trials(table):
        tr = clean_trial(key, time_s, q, min_frames=cfg.normalize.min_frames,
                         max_gap_frames=cfg.normalize.max_gap_frames, flat_tol_rad=cfg.normalize.flat_tol_rad)
        if not isinstance(tr, Rejected):
            trials.append(tr)
    whole = normalize_trials(trials, cfg.normalize)
    out = read_normalized(ctx.stage_dir("normalize"))
    assert out.keys == whole.keys and len(out.keys) == 19
    assert_array_equal(out.curves, whole.curves)
    assert_array_equal(out.stretch, whole.stretch)
    # The checked trials are not part of the output.
    assert not (ctx.stage_dir("normalize") / normalize.CLEANED_DIR).exists()


def test_partitions_are_read_in_subject_order(tmp_path) -> None:
    """subject-100.parquet comes after subject-99.parquet (not between 10 and 11, as the names sort)."""
    _, ctx = stage_context(tmp_path)
    table = make_dataset(subjects=1, tasks=(1,), reps=1)
    parts = [table.set_column(0, "subject", pa.array(np.full(table.num_rows, s, np.int16))) for s in (9, 100, 11)]
    folder = write_joints_folder(pa.concat_tables(parts), ctx)
    assert [p.name for p in joints_partitions(folder.parent)] == [
        "subject-09.parquet", "subject-11.parquet", "subject-100.parquet",
    ]


def test_short_gaps_are_filled_and_long_ones_rejected() -> None:
    t = np.arange(100) / 100.0
    q = np.tile(np.sin(np.pi * t)[:, None], (1, 7))
    q[40:43] = np.nan  # 3 frames: filled
    q[:2] = np.nan  # leading: trimmed
    tr = clean_trial((1, 1, 1), t, q.copy(), min_frames=20, max_gap_frames=5, flat_tol_rad=1e-3)
    assert not isinstance(tr, Rejected) and tr.q_rad.shape == (98, 7) and np.all(np.isfinite(tr.q_rad))
    assert_allclose(tr.q_rad[38:41, 0], np.sin(np.pi * t[40:43]), atol=2e-3)
    q[60:70] = np.nan
    rej = clean_trial((1, 1, 2), t, q, min_frames=20, max_gap_frames=5, flat_tol_rad=1e-3)
    assert isinstance(rej, Rejected)
    assert rej.reason == "nan_samples" and "a run of 10 frames" in rej.detail


def test_gaps_at_the_ends_are_trimmed_before_the_gap_limit_is_applied() -> None:
    t = np.arange(200) / 100.0
    q = np.tile(np.sin(np.pi * t / 2)[:, None], (1, 7))
    q[:106] = np.nan  # a long run at the start (the recording started before the markers were seen)
    q[190:] = np.nan  # and one at the end
    tr = clean_trial((1, 1, 1), t, q.copy(), min_frames=20, max_gap_frames=5, flat_tol_rad=1e-3)
    assert not isinstance(tr, Rejected) and tr.q_rad.shape == (84, 7) and np.all(np.isfinite(tr.q_rad))
    assert_allclose(tr.q_rad[:, 0], np.sin(np.pi * t[106:190] / 2))
    q[:] = np.nan  # nothing left after trimming
    rej = clean_trial((1, 1, 2), t, q, min_frames=20, max_gap_frames=5, flat_tol_rad=1e-3)
    assert isinstance(rej, Rejected) and rej.reason == "too_short" and "0 usable frames" in rej.detail


def test_flag_columns_mark_samples_bad() -> None:
    table = make_dataset(subjects=1, tasks=(1,), reps=1)
    n = table.num_rows
    bad = np.zeros(n, bool)
    bad[50:60] = True
    table = table.append_column("diverged", pa.array(bad))
    (_, _, q), = split_trials(table)
    assert np.isnan(q[50:60]).all() and np.isfinite(q[:50]).all()
    table = table.drop_columns(["diverged"]).append_column("valid", pa.array(~bad))
    (_, _, q), = split_trials(table)
    assert np.isnan(q[50:60]).all()


def test_every_trial_rejected_fails_clearly(tmp_path) -> None:
    cfg, ctx = stage_context(tmp_path)
    table = make_dataset(subjects=1, tasks=(1,), reps=2, nan_trials=((1, 1, 1), (1, 1, 2)))
    write_joints_folder(table, ctx)
    with pytest.raises(StageFailed, match="every trial .* was rejected"):
        run_as(cfg, ctx, "normalize")
    assert pq.read_table(ctx.run_dir / REJECTED_FILE).num_rows == 2
    assert not (normalized_path(ctx.stage_dir("normalize"))).exists()


def test_missing_input_names_the_identify_stage(tmp_path) -> None:
    cfg, ctx = stage_context(tmp_path)
    with pytest.raises(MissingInputError, match="identify"):
        run_stages(cfg, ctx)


@pytest.mark.parametrize(
    "override, match",
    [
        ("normalize.method=warp", "normalize.method"),
        ("normalize.reference=best", "normalize.reference"),
        ("normalize.n_samples=2", "normalize.n_samples"),
        ("normalize.max_stretch_ratio=0.5", "normalize.max_stretch_ratio"),
        ("normalize.dtw_window_fraction=0", "normalize.dtw_window_fraction"),
    ],
)
def test_bad_config_fails_at_start_up(override, match) -> None:
    with pytest.raises(STARTUP_ERRORS, match=match):
        check_start_up("normalize", [override])


@pytest.mark.parametrize(
    "options",
    [
        ["normalize.method=dtw"],
        ["normalize.method=elastic"],
        ["normalize.reference=global", "normalize.reference_iterations=1"],
    ],
)
def test_alternative_options_run_the_stage(tmp_path, options) -> None:
    cfg, ctx = stage_context(tmp_path, extra=[*options, "rerun=off", "normalize.n_samples=50"])
    write_joints_folder(make_dataset(subjects=2, tasks=(1, 12), reps=2), ctx)
    ctx = run_as(cfg, ctx, "normalize")
    keys, t_norm, curves = _read(ctx.stage_dir("normalize"))
    rejected = read_table(ctx.stage_dir("normalize") / REJECTED_FILE).num_rows
    assert np.all(np.isfinite(curves)) and curves.shape[1:] == (50, 7)
    assert len(keys) + rejected == 8  # every trial is kept or recorded
    refs = __import__("json").loads((ctx.run_dir / "normalize_summary.json").read_text())["references"]
    if "normalize.reference=global" in options:
        # One reference for different motions: the reference's task aligns, the
        # other may not (eq. 4 cannot map one motion onto another); none is lost silently.
        assert list(refs) == ["all"]
        assert {k for k in keys if k[1] == refs["all"][1]} == {(s, refs["all"][1], r) for s in (1, 2) for r in (1, 2)}
    else:
        assert list(refs) == ["task-01", "task-12"] and len(keys) == 8


def test_normalize_and_fpca_on_the_synth_stage_truth(tiny_dataset, tmp_path) -> None:
    """The synth stage's ``truth/joints.parquet`` (same columns as identify's output) as a joints/ folder."""
    from pipeline.core.artifacts.fpca import read_basis
    from testkit.pipeline_helpers import compose_config, context_for, run_stage

    overrides = [o for o in tiny_dataset.overrides if not o.startswith("paths.processed=")]
    overrides += [f"paths.processed={tmp_path / 'processed'}", "fpca.n_components=3", "rerun=off"]
    truth = read_table(tiny_dataset.raw_dir / "truth" / "joints.parquet")
    write_joints_folder(truth, context_for(compose_config(["+stage=normalize", *overrides]), tmp_path / "run"))
    _, ctx = run_stage("normalize", overrides, tmp_path / "run")
    keys, _, curves = _read(ctx.stage_dir("normalize"))
    assert len(keys) == 12 and np.all(np.isfinite(curves))
    _, ctx = run_stage("fpca", overrides, tmp_path / "run")
    basis = read_basis(ctx.stage_dir("fpca"))
    assert (ctx.processed_dir / "fpca" / "all").resolve() == ctx.stage_dir("fpca")  # the readable alias
    assert basis.components.shape == (7, 3, 100)
    assert np.all(np.diff(basis.explained_variance_ratio, axis=1) <= 1e-12)
