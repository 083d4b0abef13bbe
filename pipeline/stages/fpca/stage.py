"""The fpca stage: per-joint functional principal components (eq. 5-8).

Reads ``<processed>/normalized.parquet`` (:mod:`pipeline.core.artifacts.normalized`),
keeps the trials of the selection (``dataset.subjects``, ``tasks``,
``task_class``: a class of the dataset's task table, a lab's own included;
``exclude_subjects``), and writes into
``<processed>/fpca/<selection tag>/`` (:mod:`pipeline.core.artifacts.fpca`)

* ``basis.parquet`` and ``variance.parquet``: ``S_0..S_smax`` per joint and
  their explained-variance ratios;
* ``scores.parquet``: ``subject, task, rep, joint, q_bar, alpha_1..alpha_smax``;

and into the run folder the Fig. 4 / Fig. 5 PNGs, ``fpca_summary.json`` (the
selection, its tasks with their names, classes and trial counts, the explained
variance) and ``fpca.rrd``. Each selection has its own folder, so the jobs of a
``-m dataset.task_class=...`` or leave-one-subject-out sweep never collide.
The math is in :mod:`pipeline.core.motion.functional_pca`.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import Config
from pipeline.config.fpca import Representation
from pipeline.core.artifacts.fpca import TrialScores, fpca_folder, write_basis, write_scores
from pipeline.core.artifacts.normalized import normalized_path, read_normalized
from pipeline.core.artifacts.raw import MANIFEST
from pipeline.core.artifacts.tasks import configured_task_table, dataset_task_table
from pipeline.core.io.files import write_json
from pipeline.core.motion import functional_pca
from pipeline.core.runs.context import RunContext, dataset_selection, selection_from_config, selection_settings
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.stages import spec_of

log = logging.getLogger(__name__)


def settings(cfg: Config) -> dict[str, Any]:
    """What the basis depends on (its output key): the selection (classes, exclusions), fpca.*, seed."""
    return {"selection": selection_settings(cfg.dataset, task_table=configured_task_table(cfg)),
            "fpca": asdict(cfg.fpca), "seed": int(cfg.seed)}


def validate(cfg: Config) -> None:
    """Check what spans sections: the components against the normalised grid, and the selection keys.

    The ranges of ``fpca.*`` are checked by :class:`pipeline.config.fpca.FpcaConfig`.
    """
    c, n_samples = cfg.fpca, cfg.normalize.n_samples
    if c.n_components >= n_samples:
        raise ConfigError(f"fpca.n_components={c.n_components} must be smaller than normalize.n_samples={n_samples}")
    if c.representation == Representation.bspline and c.n_basis > n_samples:
        raise ConfigError(f"fpca.n_basis={c.n_basis} must not exceed normalize.n_samples={n_samples}")
    # task_class (a class of the dataset's tasks) / exclude_subjects errors at start-up
    selection_from_config(cfg.dataset, task_table=configured_task_table(cfg))


def upstream(cfg: Config) -> tuple[str, ...]:
    """The stages whose outputs fpca reads: its spec's ``reads`` (the normalised curves)."""
    return spec_of(__name__).reads


def inputs(cfg: Config, ctx: RunContext) -> list[Path]:
    """The normalize stage's table."""
    return [normalized_path(ctx.stage_dir("normalize"))]


def run(cfg: Config, ctx: RunContext) -> None:
    """Fit the selection's per-joint basis and write it."""
    c = cfg.fpca
    start = time.perf_counter()
    path = normalized_path(ctx.stage_dir("normalize"))
    if (ctx.raw_dir / MANIFEST).exists():
        # Only the selected trials are read: their curve matrix is what the stage holds.
        selection = dataset_selection(cfg.dataset, ctx.raw_dir)
        normalized = read_normalized(ctx.stage_dir("normalize"), subjects=selection.subjects, tasks=selection.tasks)
    else:  # no dataset manifest: what the file holds is what the selection is checked against
        normalized = read_normalized(ctx.stage_dir("normalize"))
        selection = dataset_selection(cfg.dataset, ctx.raw_dir, keys=normalized.keys)
        normalized = read_normalized(ctx.stage_dir("normalize"), subjects=selection.subjects, tasks=selection.tasks)
    keys, t_norm, curves = normalized.keys, normalized.t_norm, normalized.curves
    s_max = c.n_components
    if len(keys) <= s_max:
        raise DataError(
            f"fpca selection {selection.tag!r} holds {len(keys)} normalised trial(s) in {path}: "
            f"fpca.n_components={s_max} needs more trials than components"
        )
    # scikit-learn's PCA (inside scikit-fda's FPCA) may pick its randomized solver on large inputs, which draws
    # from numpy's global random state (no random_state is passed down): a fixed global seed keeps even that case
    # bit-reproducible. A Generator would not reach it, and reseeding otherwise would change the bases.
    np.random.seed(cfg.seed)  # noqa: NPY002 - the global state is the one scikit-learn reads
    try:
        fits = functional_pca.fit_all_joints(t_norm, curves, c)
    except ValueError as exc:
        raise DataError(f"fpca selection {selection.tag!r} ({path}): {exc}") from exc
    basis, q_bar, alpha = functional_pca.basis_and_scores(t_norm, fits)
    out = ctx.out_dir
    write_basis(basis, out)
    write_scores(TrialScores(keys=keys, q_bar=q_bar, alpha=alpha), out)
    log.info("fpca %s: basis fitted in %.1f s", selection.tag, time.perf_counter() - start)

    from pipeline.stages.fpca.figures import FIG4_FILE, FIG5_FILE, plot_fig4, plot_fig5

    mean, std, cum = functional_pca.variance_summary(basis.explained_variance_ratio)
    score_sd = np.stack([np.sqrt(f.explained_variance) for f in fits])
    q_bar_mean = np.array([f.q_bar.mean() for f in fits])
    mean_traj, contribution = functional_pca.component_contributions(basis.mean_rad, basis.components, score_sd,
                                                                      q_bar_mean)
    label = f"{cfg.dataset.name} / {selection.tag} ({len(keys)} trials)"
    ctx.run_dir.mkdir(parents=True, exist_ok=True)
    plot_fig4(basis.explained_variance_ratio, ctx.run_dir / FIG4_FILE, title=f"Explained variance per fPC: {label}")
    plot_fig5(t_norm, mean_traj, contribution, ctx.run_dir / FIG5_FILE, n_show=c.figure_components,
              title=f"Mean and fPC contributions: {label}")
    tasks = dataset_task_table(ctx.raw_dir).restricted(selection.tasks)
    trials_per_task = Counter(int(k[1]) for k in keys)
    summary = {
        "selection": selection.tag,
        "subjects": list(selection.subjects),
        "tasks": list(selection.tasks),
        # The dataset's names and classes (a lab's own tasks included; class null: a task of no class).
        "task_table": [{**r, "n_trials": trials_per_task[r["task"]]} for r in tasks.to_records()],
        "n_trials": len(keys),
        "representation": c.representation,
        "smoothing": float(c.smoothing),
        "explained_variance_ratio": {
            "per_joint": basis.explained_variance_ratio.tolist(),
            "mean": mean.tolist(),
            "sd": std.tolist(),
            "cumulative_mean": cum.tolist(),
        },
        "output": str(fpca_folder(ctx.processed_dir, selection.tag)),
    }
    write_json(summary, ctx.run_dir / "fpca_summary.json")
    log.info("fpca %s: tasks %s", selection.tag,
             "; ".join(f"{t.id} {t.name} ({t.class_label}): {trials_per_task[t.id]} trials" for t in tasks.tasks))
    log.info(
        "fpca %s: %d trials, cumulative mean explained variance %s -> %s",
        selection.tag, len(keys), " ".join(f"{100 * v:.1f}%" for v in cum[:4]),
        fpca_folder(ctx.processed_dir, selection.tag),
    )
    if cfg.rerun.enabled:
        from pipeline.stages.fpca.recording import log_fpca_recording

        log_fpca_recording(
            ctx.run_dir / "fpca.rrd", selection.tag, basis, mean_traj, contribution, keys, curves,
            cfg.rerun.trials, cfg.rerun.sample_size,
        )


def finish(cfg: Config, ctx: RunContext) -> None:
    """Nothing to add once the output is in place (computed or reused): :func:`run` writes all fpca makes."""
