"""Would an observed covariate of the held-out segment bring ``fpca_map`` closer? Leave-one-subject-out.

    .venv/bin/python tools/try_score_covariates.py [--identify DIR] [--covariates log_duration,log_amplitude]
                                                   [--shrinkage 0.8] [override ...]

``fpca_map`` conditions its Gaussian prior over a trial's fPC scores ``z`` on the start and goal
poses only. A segment's duration ``T`` (every planner is given it) and its amplitude
``||q1 - q0||`` are known too; if the scores vary with them, a prior over ``(z, x)``, with ``x``
those covariates, conditioned on the held-out ``x`` first,

    z | x ~ N(mu_z + S_zx S_xx^-1 (x - mu_x), S_zz - S_zx S_xx^-1 S_xz),

and then on both poses as ``fpca_map``'s, should come closer. ``(z, x)`` is shrunk like
``fpca_map``'s prior (:func:`pipeline.stages.evaluate.methods.shrunk_covariance`, the fixed
``--shrinkage``, default the dataset's ``evaluate.shrinkage``). For each held-out segment of the
recorded dataset (default ``dataset=ue_adl``; run ``python -m pipeline dataset=ue_adl
+stage=identify`` first), in its ``per_task`` group, this prints the median joint RMSE (deg) of
``fpca_map`` and of the covariate prior, their median paired difference and the paired Wilcoxon
p-value. It is an experiment, not a method of the stage: it is kept only if it helps.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from pipeline.config import compose_config, resolve_config
from pipeline.core.motion.trajectory import BasisInterpolant, resolve_window
from pipeline.stages.evaluate.methods import FpcaMap, fit_score_prior, score_vectors, shrunk_covariance
from pipeline.stages.evaluate.protocol import (
    HumanSegment,
    ModelSettings,
    fit_segment_basis,
    plan_folds,
    segment_features,
    training_group,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from select_evaluate import Loso  # noqa: E402 - the tools folder is not a package

ROOT = Path(__file__).resolve().parents[1]
COVARIATES = {
    "log_duration": lambda s: np.log(s.duration_s),
    "log_amplitude": lambda s: np.log(np.linalg.norm(s.q_rad[-1] - s.q_rad[0]) + 1e-3),
}


def covariates(seg: HumanSegment, names: list[str]) -> np.ndarray:
    """The covariates ``names`` of one segment, shape (len(names),)."""
    return np.array([COVARIATES[n](seg) for n in names])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--identify", default=None, help="identify output (default data/processed/<dataset>/"
                                                          "identify/all)")
    parser.add_argument("--covariates", default="log_duration", help=f"comma-separated, of {sorted(COVARIATES)}")
    parser.add_argument("--shrinkage", type=float, default=None, help="of (z, x) (default evaluate.shrinkage)")
    parser.add_argument("overrides", nargs="*", default=["dataset=ue_adl"])
    args = parser.parse_args()
    names = args.covariates.split(",")
    unknown = set(names) - set(COVARIATES)
    if unknown:
        parser.error(f"unknown covariates {sorted(unknown)}; known: {sorted(COVARIATES)}")
    cfg = resolve_config(compose_config(["+stage=evaluate", *args.overrides]))
    e = cfg.evaluate
    identify = Path(args.identify or ROOT / "data" / "processed" / cfg.dataset.name / "identify" / "all")
    segs = Loso(cfg, identify, 1).segments(e)
    settings = ModelSettings.from_config(e, cfg.fpca, cfg.plan.window(), cfg.plan.time_warp, cfg.seed)
    lam = settings.shrinkage if args.shrinkage is None else args.shrinkage
    curves = segment_features(segs, settings).curves
    plain, with_x = [], []
    for fold in plan_folds(segs, 0):
        train = np.asarray(fold.train)
        counts = Counter(segs[i].key.task for i in train)
        models: dict = {}
        for i in fold.test:
            seg = segs[i]
            group = training_group(seg.key.task, "per_task", counts, e.min_group_trials)
            if group not in models:
                members = train[[group.holds(segs[j].key) for j in train]]
                basis, q_bar, alpha = fit_segment_basis(curves[members], settings)
                window = resolve_window(settings.basis_window, basis, settings.time_warp)
                values = BasisInterpolant.from_basis(basis, window, warp=settings.time_warp).evaluate
                prior = fit_score_prior(q_bar, alpha, None, shrinkage=settings.shrinkage)
                z = score_vectors(q_bar, alpha)
                x = np.stack([covariates(segs[j], names) for j in members])
                mean, cov, _ = shrunk_covariance(np.hstack([z, x]), lam)
                d = z.shape[1]
                gain = np.linalg.solve(cov[d:, d:], cov[d:, :d]).T  # S_zx S_xx^-1, (d, n_x)
                conditional = cov[:d, :d] - gain @ cov[d:, :d]
                models[group] = (FpcaMap(prior=prior, basis_values=values), prior, mean, gain,
                                 (conditional + conditional.T) / 2.0)
            fpca, prior, mean, gain, conditional = models[group]
            d = gain.shape[0]
            q = fpca.generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s, seg.time_s)
            plain.append(np.degrees(np.sqrt(np.mean((q - seg.q_rad) ** 2))))
            shifted = replace(prior, mean=mean[:d] + gain @ (covariates(seg, names) - mean[d:]), cov=conditional)
            q = fpca.with_prior(shifted).generate(seg.q_rad[0], seg.q_rad[-1], seg.duration_s, seg.time_s)
            with_x.append(np.degrees(np.sqrt(np.mean((q - seg.q_rad) ** 2))))
    a, b = np.array(plain), np.array(with_x)
    print(f"{len(a)} held-out segments of dataset={cfg.dataset.name}, per_task, covariates {names}, "
          f"shrinkage of (z, x) {lam}")
    print(f"median joint RMSE: fpca_map {np.median(a):.3f} deg, with the covariates {np.median(b):.3f} deg; "
          f"median paired difference {np.median(b - a):+.3f} deg, Wilcoxon p {wilcoxon(b, a).pvalue:.3g}")


if __name__ == "__main__":
    main()
