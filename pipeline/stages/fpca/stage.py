"""The fpca stage: per-joint functional principal components (eq. 5-8).

Reads ``<processed>/normalized.parquet`` (normalize stage), keeps the trials
of the selection (``dataset.subjects``, ``tasks``, ``task_class``,
``exclude_subjects``), and writes into ``<processed>/fpca/<selection tag>/``

* ``basis.parquet`` and ``variance.parquet`` (:func:`pipeline.core.basis.write_basis`);
* ``scores.parquet``: ``subject, task, rep, joint, q_bar, alpha_1..alpha_smax``;

and into the run folder the Fig. 4 / Fig. 5 PNGs, ``fpca_summary.json`` and
``fpca.rrd``. Each selection has its own folder, so the jobs of a
``-m dataset.task_class=...`` or leave-one-subject-out sweep never collide.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from pipeline.config.fpca import Representation
from pipeline.core.basis import FunctionalBasis, write_basis
from pipeline.core.context import Selection, RunContext, selection_from_config
from pipeline.core.errors import ConfigError, DataError
from pipeline.core.io import write_json, write_table
from pipeline.core.rawdata import MANIFEST, read_manifest
from pipeline.stages.fpca.functional_pca import fit_all_joints
from pipeline.stages.normalize.stage import NORMALIZED_FILE, read_normalized

log = logging.getLogger(__name__)

SCORES_FILE = "scores.parquet"


def scores_schema(s_max: int) -> pa.Schema:
    """Schema of ``scores.parquet`` for ``s_max`` components."""
    return pa.schema(
        [
            pa.field("subject", pa.int16(), nullable=False),
            pa.field("task", pa.int8(), nullable=False),
            pa.field("rep", pa.int8(), nullable=False),
            pa.field("joint", pa.int8(), nullable=False),
            pa.field("q_bar", pa.float64(), nullable=False),
        ]
        + [pa.field(f"alpha_{i}", pa.float64(), nullable=False) for i in range(1, s_max + 1)]
    )


def validate(cfg: Any) -> None:
    """Check what spans sections: the components against the normalised grid, and the selection keys.

    The ranges of ``fpca.*`` are checked by :class:`pipeline.config.fpca.FpcaConfig`.
    """
    c, n_samples = cfg.fpca, cfg.normalize.n_samples
    if c.n_components >= n_samples:
        raise ConfigError(f"fpca.n_components={c.n_components} must be smaller than normalize.n_samples={n_samples}")
    if c.representation == Representation.bspline and c.n_basis > n_samples:
        raise ConfigError(f"fpca.n_basis={c.n_basis} must not exceed normalize.n_samples={n_samples}")
    selection_from_config(cfg.dataset)  # task_class / exclude_subjects errors at start-up


def inputs(cfg: Any, ctx: RunContext) -> list[Path]:
    """The normalize stage's table."""
    return [ctx.processed_dir / NORMALIZED_FILE]


def output_dir(ctx: RunContext, selection: Selection) -> Path:
    """``<processed>/fpca/<selection tag>``."""
    return ctx.processed_dir / "fpca" / selection.tag


def resolve_selection(cfg: Any, ctx: RunContext, keys: list[tuple[int, int, int]]) -> Selection:
    """The selection, checked against the dataset's manifest (or, without one, the trials present)."""
    if (ctx.raw_dir / MANIFEST).exists():
        manifest = read_manifest(ctx.raw_dir)
        subjects = [int(s) for s in manifest["subjects"]]
        tasks = [int(t) for t in manifest["tasks"]]
    else:
        subjects = sorted({k[0] for k in keys})
        tasks = sorted({k[1] for k in keys})
    return selection_from_config(cfg.dataset, subjects, tasks)


def scores_table(keys: list[tuple[int, int, int]], fits: list, s_max: int) -> pa.Table:
    """One row per (trial, joint): q_bar and the scores."""
    n = len(keys)
    k = np.array(keys, dtype=np.int64).reshape(n, 3)
    cols: dict[str, Any] = {
        "subject": np.tile(k[:, 0], 7).astype(np.int16),
        "task": np.tile(k[:, 1], 7).astype(np.int8),
        "rep": np.tile(k[:, 2], 7).astype(np.int8),
        "joint": np.repeat(np.arange(1, 8), n).astype(np.int8),
        "q_bar": np.concatenate([f.q_bar for f in fits]),
    }
    for i in range(s_max):
        cols[f"alpha_{i + 1}"] = np.concatenate([f.scores[:, i] for f in fits])
    table = pa.table(cols, schema=scores_schema(s_max))
    return table.sort_by([("subject", "ascending"), ("task", "ascending"), ("rep", "ascending"), ("joint", "ascending")])


def run(cfg: Any, ctx: RunContext) -> None:
    """Fit the selection's per-joint basis and write it."""
    c = cfg.fpca
    start = time.perf_counter()
    path = ctx.processed_dir / NORMALIZED_FILE
    keys, t_norm, curves = read_normalized(path)
    selection = resolve_selection(cfg, ctx, keys)
    chosen = np.array([k[0] in selection.subjects and k[1] in selection.tasks for k in keys], dtype=bool)
    keys = [k for k, ok in zip(keys, chosen) if ok]
    curves = curves[chosen]
    s_max = int(c.n_components)
    if len(keys) <= s_max:
        raise DataError(
            f"fpca selection {selection.tag!r} holds {len(keys)} normalised trial(s) in {path}: "
            f"fpca.n_components={s_max} needs more trials than components"
        )
    # scikit-learn's PCA may pick its randomized solver on large inputs; a
    # fixed global seed keeps even that case bit-reproducible.
    np.random.seed(int(cfg.seed))
    try:
        fits = fit_all_joints(
            t_norm, curves, s_max, representation=c.representation, n_basis=int(c.n_basis), smoothing=float(c.smoothing)
        )
    except ValueError as exc:
        raise DataError(f"fpca selection {selection.tag!r} ({path}): {exc}") from exc
    basis = FunctionalBasis(
        t_norm=t_norm,
        mean_rad=np.stack([f.mean for f in fits]),
        components=np.stack([f.components for f in fits]),
        explained_variance_ratio=np.stack([f.explained_variance_ratio for f in fits]),
    )
    out = output_dir(ctx, selection)
    write_basis(basis, out)
    write_table(scores_table(keys, fits, s_max), out / SCORES_FILE)
    t_fit = time.perf_counter() - start

    from pipeline.stages.fpca.figures import FIG4_FILE, FIG5_FILE, component_contributions, plot_fig4, plot_fig5, variance_summary

    mean, std, cum = variance_summary(basis.explained_variance_ratio)
    score_sd = np.stack([np.sqrt(f.explained_variance) for f in fits])
    q_bar_mean = np.array([f.q_bar.mean() for f in fits])
    mean_traj, contribution = component_contributions(basis, score_sd, q_bar_mean)
    label = f"{cfg.dataset.name} / {selection.tag} ({len(keys)} trials)"
    ctx.run_dir.mkdir(parents=True, exist_ok=True)
    plot_fig4(basis.explained_variance_ratio, ctx.run_dir / FIG4_FILE, title=f"Explained variance per fPC: {label}")
    plot_fig5(t_norm, mean_traj, contribution, ctx.run_dir / FIG5_FILE, n_show=int(c.figure_components), title=f"Mean and fPC contributions: {label}")
    summary = {
        "selection": selection.tag,
        "subjects": list(selection.subjects),
        "tasks": list(selection.tasks),
        "n_trials": len(keys),
        "representation": c.representation,
        "smoothing": float(c.smoothing),
        "explained_variance_ratio": {
            "per_joint": basis.explained_variance_ratio.tolist(),
            "mean": mean.tolist(),
            "sd": std.tolist(),
            "cumulative_mean": cum.tolist(),
        },
        "output": str(out),
        "seconds_fit": t_fit,
    }
    write_json(summary, ctx.run_dir / "fpca_summary.json")
    log.info(
        "fpca %s: %d trials, cumulative mean explained variance %s -> %s",
        selection.tag, len(keys), " ".join(f"{100 * v:.1f}%" for v in cum[:4]), out,
    )
    if cfg.rerun.enabled:
        from pipeline.stages.fpca.figures import log_fpca_recording

        log_fpca_recording(
            ctx.run_dir / "fpca.rrd", selection.tag, basis, mean_traj, contribution, keys, curves,
            cfg.rerun.trials, int(cfg.rerun.sample_size),
        )
