"""Would another prior bring ``fpca_map`` closer to people? Three experiments, by leave-one-subject-out.

    .venv/bin/python tools/try_fpca_priors.py covariates [--covariates log_duration,log_amplitude]
                                                         [--shrinkage 0.8] [override ...]
    .venv/bin/python tools/try_fpca_priors.py pooled [--shrinkage 0.5] [override ...]
    .venv/bin/python tools/try_fpca_priors.py local [--bandwidths 0.25,0.5,1,2] [override ...]

Each is scored against ``fpca_map (per_task)`` on every held-out segment of a recorded dataset
(default ``dataset=ue_adl``; run ``python -m pipeline dataset=ue_adl '+stage=[synth,calibrate,identify]'`` first,
or give ``--identify``; the trials of the dataset's selection, as the evaluate stage reads them),
and print the median joint RMSEs (deg) of both (``local``: one line per bandwidth), their median
paired difference and the paired Wilcoxon p-value. They are experiments, not methods of the stage: one
is kept only if it helps.

* ``covariates``: ``fpca_map`` conditions its Gaussian prior over a trial's fPC scores ``z`` on
  the start and goal poses only. A segment's duration ``T`` (every planner is given it) and its
  amplitude ``||q1 - q0||`` are known too; if the scores vary with them, a prior over ``(z, x)``,
  with ``x`` those covariates, conditioned on the held-out ``x`` first,

      z | x ~ N(mu_z + S_zx S_xx^-1 (x - mu_x), S_zz - S_zx S_xx^-1 S_xz),

  and then on both poses as ``fpca_map``'s, should come closer. ``(z, x)`` is shrunk like
  ``fpca_map``'s prior (:func:`pipeline.stages.evaluate.methods.shrunk_covariance`, the fixed
  ``--shrinkage``, default the dataset's ``evaluate.shrinkage``).
* ``pooled``: the fold's basis fitted on all training segments, each task's prior mean its own
  segments' mean score vector and one covariance for all tasks, of the scores less their task's
  mean (shrunk by ``--shrinkage``, default 0.5): a task of few segments borrows the others' spread
  instead of estimating its own.
* ``local``: the per-task prior's mean replaced by the training segments' mean score vector
  weighted by a Gaussian kernel of their start and goal poses' distance to the held-out ones,

      w_j = exp(-||x_j - x||^2 / (2 h^2)),   x = (q_start, q_goal) in rad,   h = b median_j ||x_j - x||,

  for each bandwidth factor ``b`` of ``--bandwidths`` (the covariance stays the group's; as
  ``b`` grows the prior is ``fpca_map``'s). It asks whether the scores depend on the poses
  non-linearly, which the Gaussian's linear conditioning cannot follow: a mixture per task in the
  limit of one component per segment.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from pipeline.config import compose_config, resolve_config
from pipeline.core.motion.trajectory import BasisInterpolant, resolve_window
from pipeline.stages.evaluate.methods import FpcaMap, ScorePrior, fit_score_prior, score_vectors, shrunk_covariance
from pipeline.stages.evaluate.protocol import (
    FoldData,
    Group,
    HumanSegment,
    ModelSettings,
    fit_segment_basis,
    plan_folds,
    segment_features,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from select_evaluate import Loso, chosen_inputs  # noqa: E402 - the tools folder is not a package

COVARIATES = {
    "log_duration": lambda s: np.log(s.duration_s),
    "log_amplitude": lambda s: np.log(np.linalg.norm(s.q_rad[-1] - s.q_rad[0]) + 1e-3),
}


def covariates(seg: HumanSegment, names: list[str]) -> np.ndarray:
    """The covariates ``names`` of one segment, shape (len(names),)."""
    return np.array([COVARIATES[n](seg) for n in names])


@dataclass
class FoldGroups:
    """One fold's per-task training groups, as the evaluate stage forms them (its :class:`FoldData`), and the
    experiments' models of them (made once)."""

    data: FoldData
    cache: dict = field(default_factory=dict)

    @property
    def segs(self) -> Sequence[HumanSegment]:
        return self.data.segments

    def group(self, seg: HumanSegment) -> Group:
        """The per_task group ``fpca_map`` learns from for the held-out ``seg``."""
        return self.data.group(seg.key.task, "per_task")

    def members(self, group: Group) -> np.ndarray:
        """The training segments of ``group`` (indices into ``segs``)."""
        return self.data.members(group)

    def model(self, group: Group) -> tuple[FpcaMap, ScorePrior, np.ndarray, np.ndarray]:
        """:func:`_fold_fpca` of ``group``'s segments."""
        if group not in self.cache:
            self.cache[group] = _fold_fpca(self.data.features.curves[self.members(group)], self.data.settings)
        return self.cache[group]


def _per_task_fpca(groups: FoldGroups, seg: HumanSegment) -> np.ndarray:
    """``fpca_map (per_task)``'s motion for ``seg``."""
    return groups.model(groups.group(seg))[0].generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s, seg.time_s)


def _fold_fpca(curves: np.ndarray, settings: ModelSettings) -> tuple[FpcaMap, ScorePrior, np.ndarray, np.ndarray]:
    """``fpca_map`` on a group's segments ``curves`` (n, n_samples, 7), its prior, and the scores (q_bar, alpha)."""
    basis, q_bar, alpha = fit_segment_basis(curves, settings)
    window = resolve_window(settings.basis_window, basis, settings.time_warp)
    values = BasisInterpolant.from_basis(basis, window, warp=settings.time_warp).evaluate
    prior = fit_score_prior(q_bar, alpha, None, shrinkage=settings.shrinkage)
    return FpcaMap(prior=prior, basis_values=values), prior, q_bar, alpha


def _rmse_deg(q: np.ndarray, seg: HumanSegment) -> float:
    return float(np.degrees(np.sqrt(np.mean((q - seg.q_rad) ** 2))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", choices=["covariates", "pooled", "local"])
    parser.add_argument("--identify", default=None, help="identify output (default: the one the evaluate stage "
                                                          "of these settings reads)")
    parser.add_argument("--covariates", default="log_duration", help=f"comma-separated, of {sorted(COVARIATES)}")
    parser.add_argument("--shrinkage", type=float, default=None,
                        help="covariates: of (z, x) (default evaluate.shrinkage); pooled: of the pooled covariance "
                             "(default 0.5)")
    parser.add_argument("--bandwidths", default="0.25,0.5,1,2",
                        help="local: comma-separated kernel widths, in medians of the distances to the held-out poses")
    parser.add_argument("overrides", nargs="*", default=["dataset=ue_adl"])
    args = parser.parse_args()
    names = args.covariates.split(",")
    unknown = set(names) - set(COVARIATES)
    if unknown:
        parser.error(f"unknown covariates {sorted(unknown)}; known: {sorted(COVARIATES)}")
    cfg = resolve_config(compose_config(["+stage=evaluate", *args.overrides]))
    e = cfg.evaluate
    identify, raw_dir = chosen_inputs(cfg, args.identify, args.overrides, parser)
    loso = Loso(cfg, identify, 1, raw_dir)
    segs = loso.segments(e)
    settings = ModelSettings.from_config(e, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, cfg.seed)
    default = settings.shrinkage if args.experiment == "covariates" else 0.5
    lam = default if args.shrinkage is None else args.shrinkage
    features = segment_features(segs, settings)
    widths = [float(b) for b in args.bandwidths.split(",")]
    labels = ([f"bandwidth {b:g}" for b in widths] if args.experiment == "local"
              else [f"covariates {names}" if args.experiment == "covariates" else "per-task means, pooled covariance"])
    plain: list[float] = []
    other: dict[str, list[float]] = {label: [] for label in labels}
    for index, fold in enumerate(plan_folds(segs, 0)):
        train = np.asarray(fold.train)
        groups = FoldGroups(FoldData(index, segs, features, train, np.asarray(fold.test), settings, e.min_group_trials,
                                     loso.tasks))
        if args.experiment == "pooled":
            everyone, prior, q_bar, alpha = _fold_fpca(features.curves[train], settings)
            z = score_vectors(q_bar, alpha)
            tasks = np.array([segs[i].key.task for i in train])
            task_mean = {int(t): z[tasks == t].mean(axis=0) for t in np.unique(tasks)}
            _, pooled_cov, _ = shrunk_covariance(z - np.stack([task_mean[int(t)] for t in tasks]), lam)
        for i in fold.test:
            seg = segs[i]
            plain.append(_rmse_deg(_per_task_fpca(groups, seg), seg))
            if args.experiment == "pooled":
                mean = task_mean.get(seg.key.task, z.mean(axis=0))
                generators = [everyone.with_prior(replace(prior, mean=mean, cov=pooled_cov))]
            elif args.experiment == "local":
                generators = _local(groups, seg, widths)
            else:
                generators = [_with_covariates(groups, seg, names, lam)]
            for label, generator in zip(labels, generators, strict=True):
                q = generator.generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s, seg.time_s)
                other[label].append(_rmse_deg(q, seg))
    a = np.array(plain)
    print(f"{len(a)} held-out segments of dataset={cfg.dataset.name}; fpca_map (per_task) {np.median(a):.3f} deg")
    for label, values in other.items():
        b = np.array(values)
        shrunk = f", shrinkage {lam}" if args.experiment != "local" else ""
        print(f"{args.experiment} ({label}{shrunk}): median joint RMSE {np.median(b):.3f} deg; "
              f"median paired difference {np.median(b - a):+.3f} deg, Wilcoxon p {wilcoxon(b, a).pvalue:.3g}")


def _local(groups: FoldGroups, seg: HumanSegment, widths: list[float]) -> list[FpcaMap]:
    """The per-task ``fpca_map`` with its prior mean the kernel-weighted training mean, one per bandwidth factor."""
    group = groups.group(seg)
    fpca, prior, q_bar, alpha = groups.model(group)
    key = (group, "poses")
    if key not in groups.cache:
        poses = np.stack([np.concatenate([groups.segs[j].q_rad[0], groups.segs[j].q_rad[-1]])
                          for j in groups.members(group)])
        groups.cache[key] = (score_vectors(q_bar, alpha), poses)
    z, poses = groups.cache[key]
    d2 = np.sum((poses - np.concatenate([seg.q_rad[0], seg.q_rad[-1]])) ** 2, axis=1)
    scale2 = max(float(np.median(d2)), 1e-12)
    out = []
    for b in widths:
        w = np.exp(-(d2 - d2.min()) / (2.0 * b * b * scale2))  # less the nearest: no underflow to all zeros
        out.append(fpca.with_prior(replace(prior, mean=(w @ z) / w.sum())))
    return out


def _with_covariates(groups: FoldGroups, seg: HumanSegment, names: list[str], lam: float) -> FpcaMap:
    """The per-task ``fpca_map`` with its prior conditioned on ``seg``'s covariates ``names`` first."""
    group = groups.group(seg)
    fpca, prior, q_bar, alpha = groups.model(group)
    key = (group, "covariates")
    if key not in groups.cache:
        z = score_vectors(q_bar, alpha)
        x = np.stack([covariates(groups.segs[j], names) for j in groups.members(group)])
        mean, cov, _ = shrunk_covariance(np.hstack([z, x]), lam)
        d = z.shape[1]
        gain = np.linalg.solve(cov[d:, d:], cov[d:, :d]).T  # S_zx S_xx^-1, (d, n_x)
        conditional = cov[:d, :d] - gain @ cov[d:, :d]
        groups.cache[key] = (mean, gain, (conditional + conditional.T) / 2.0)
    mean, gain, conditional = groups.cache[key]
    d = gain.shape[0]
    shifted = replace(prior, mean=mean[:d] + gain @ (covariates(seg, names) - mean[d:]), cov=conditional)
    return fpca.with_prior(shifted)


if __name__ == "__main__":
    main()
