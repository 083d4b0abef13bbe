"""Choose the evaluation's method settings by leave-one-subject-out on a recorded dataset, and freeze them.

    .venv/bin/python tools/select_evaluate.py [--identify DIR] [--write] [--json PATH] [override ...]

Reads the identified joints of the dataset (``--identify``, default the identify
output the evaluate stage of these settings reads: run ``python -m pipeline
dataset=ue_adl '+stage=[synth,calibrate,identify]'`` first) and the trials of the dataset's selection,
cuts the segments with the config's rules, and for
each setting below scores every candidate by leave-one-subject-out, changing
one setting at a time from the frozen ones (coordinate search, in this order,
each later step using the earlier choices):

1. **segment rules** (``evaluate.segments.*``): these change the targets, not
   a planner, so they are not chosen by a planner's error; the criterion is the
   median joint RMSE of ``human_repeat`` (how alike one person's repetitions
   are, cut by the rule) among the rules that keep at least as many segments
   as the shipped rule;
2. **fpca_map**: ``evaluate.n_components``, then ``evaluate.shrinkage``, then
   the per-task groups' fallback size ``evaluate.min_group_trials`` (shared by
   every learned method; judged by the primary method), by
   ``fpca_map (per_task)``'s median joint RMSE; then **fpca_map_personal**'s
   ``evaluate.personal_shrinkage`` and ``personal_between_scale`` by its ``k = 2``
   rows' (``per_task``), on the chosen basis;
3. **promp**: ``evaluate.promp.n_weights_per_dim`` and ``covariance``, by
   ``promp (per_task)``'s;
4. **dmp**: ``evaluate.dmp.n_weights_per_dim``, ``alpha_y`` and
   ``smooth_scaling``, by ``dmp (per_task)``'s, among the candidates whose
   median goal error is below :data:`MAX_GOAL_ERROR_RAD` (a soft spring-damper
   would otherwise trade reaching the goal for shape).

In steps 2-4 the candidates are scored on the same segments, so they are also compared trial by
trial: a candidate that another eligible one beats (a median paired difference below 0 with a
paired Wilcoxon p-value below :data:`PAIRED_ALPHA`) is not eligible, however low its median. Of
candidates with the same median, the setting's current value (the schema's default) is kept. The
median of the RMSEs can fall while most trials get a little worse; such a candidate is not closer
to people.

Prints the table (setting, candidates with their median joint RMSE, chosen,
criterion); ``--write`` rewrites the ``evaluate:`` block of
``conf/dataset/<dataset>.yaml`` with the choices and the table
(``evaluate.selection``, which the evaluate stage's report repeats). Extra
arguments are Hydra overrides (default ``dataset=ue_adl``). Hand-path figures
are not computed here (joint RMSE is the criterion).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from joblib import Parallel, delayed
from scipy.stats import wilcoxon

from pipeline.config import compose_config, resolve_config
from pipeline.config.evaluate import EvaluateConfig, SegmentConfig
from pipeline.core.artifacts.joints import read_joints
from pipeline.stages.evaluate.protocol import ModelSettings, cut_segments, plan_folds, segment_features
from pipeline.stages.evaluate.stage import _fold_job, _FoldJob, _trials

ROOT = Path(__file__).resolve().parents[1]

#: Candidates per setting, in search order: (keys, values, the method whose per_task rows judge them).
SEGMENT_CANDIDATES = {
    "segments.lowpass_hz": [4.0, 6.0, 10.0],
    "segments.dip_prominence": [0.1, 0.2, 0.3],
    "segments.stop_frac": [0.03, 0.05, 0.1],
}
METHOD_CANDIDATES: list[tuple[str, list[Any], str]] = [
    ("n_components", [2, 3, 4, 6, 8, 10, 12, 16, 20], "fpca_map"),
    ("shrinkage", [None, 0.3, 0.5, 0.8, 0.9, 1.0], "fpca_map"),
    ("min_group_trials", [5, 10, 20, 30, 60], "fpca_map"),
    ("personal_shrinkage", [None, 0.3, 0.5, 0.8, 0.9, 1.0], "fpca_map_personal k=2"),
    ("personal_between_scale", [0.5, 1.0, 2.0, 4.0, 10.0], "fpca_map_personal k=2"),
    ("promp.n_weights_per_dim", [5, 8, 10, 15], "promp"),
    ("promp.covariance", ["per_joint", "full"], "promp"),
    ("dmp.n_weights_per_dim", [5, 10, 20, 40], "dmp"),
    ("dmp.alpha_y", [5.0, 10.0, 15.0, 25.0, 50.0], "dmp"),
    ("dmp.smooth_scaling", [False, True], "dmp"),
]


#: A candidate whose method misses the goal by more than this (median over trials, rad) is not eligible.
MAX_GOAL_ERROR_RAD = 0.01

#: A method candidate that another candidate beats trial by trial at this level (paired Wilcoxon test) is not
#: eligible, whatever its median: a lower median of the RMSEs can come with most trials a little worse.
PAIRED_ALPHA = 0.05


def _set(e: EvaluateConfig, key: str, value: Any) -> EvaluateConfig:
    """A copy of ``e`` with the dotted ``key`` (under evaluate.) set to ``value``."""
    head, _, tail = key.partition(".")
    if not tail:
        return replace(e, **{head: value})
    return replace(e, **{head: replace(getattr(e, head), **{tail: value})})


def _get(e: EvaluateConfig, key: str) -> Any:
    head, _, tail = key.partition(".")
    return getattr(getattr(e, head), tail) if tail else getattr(e, head)


def stage_inputs(cfg) -> tuple[Path, Path]:
    """The identify output and the raw dataset that ``cfg``'s evaluate stage reads (the folders keyed by its
    settings, as the runner finds them); the folder names the stage to run if it is missing."""
    import tempfile

    from pipeline import runner
    from pipeline.core.runs.context import RunContext

    with tempfile.TemporaryDirectory() as tmp:
        ctx = RunContext.from_config(cfg, Path(tmp))
        ctx = runner.with_outputs(ctx, runner.stage_outputs(cfg, ctx, ["synth", "identify"]))
    return ctx.stage_dir("identify"), ctx.raw_dir


def chosen_inputs(cfg, identify: str | None, overrides: Sequence[str],
                  parser: argparse.ArgumentParser) -> tuple[Path, Path]:
    """The identify output to read (``--identify`` if given, else :func:`stage_inputs`'s) and the raw dataset;
    a missing one is a command-line error naming the stages to run."""
    default, raw_dir = stage_inputs(cfg)
    if identify:
        return Path(identify), raw_dir
    if not default.exists():
        parser.error(f"{default}: no identify output of these settings; run python -m pipeline "
                     f"{' '.join(overrides)} '+stage=[synth,calibrate,identify]' first (or give --identify)")
    return default, raw_dir


class Loso:
    """Leave-one-subject-out scoring of one method on the identified trials, settings varied in process.

    It reads what the evaluate stage reads: the trials of the dataset's selection (its subjects and
    tasks, exclusions applied) and the dataset's task table (a lab's own tasks and classes), which
    the per-task groups fall back through.
    """

    def __init__(self, cfg, identify: Path, n_jobs: int, raw_dir: Path | None = None) -> None:
        from pipeline.core.artifacts.tasks import dataset_task_table
        from pipeline.core.runs.context import dataset_selection

        self.cfg = cfg
        self.n_jobs = n_jobs
        table = read_joints(identify, columns=["subject", "task", "rep", "frame", "time_s",
                                               *[f"q{j}" for j in range(1, 8)], "ok"])
        have = sorted({(int(s), int(t))
                       for s, t in zip(table["subject"].to_numpy(), table["task"].to_numpy(), strict=True)})
        raw = raw_dir if raw_dir is not None else identify / "no raw dataset"
        selection = dataset_selection(cfg.dataset, raw, keys=[(s, t, 0) for s, t in have])
        self.tasks = dataset_task_table(raw).restricted(selection.tasks)
        self.trials = _trials(table, set(selection.subjects), set(selection.tasks))

    def segments(self, e: EvaluateConfig):
        return cut_segments(self.trials, e)[0]

    def rows(self, e: EvaluateConfig, methods: Sequence[str]) -> pd.DataFrame:
        e = replace(e, methods=list(methods))
        segments = self.segments(e)
        settings = ModelSettings.from_config(e, self.cfg.fpca, self.cfg.plan.window(), self.cfg.plan.time_warp,
                                             self.cfg.seed)
        features = segment_features(segments, settings)
        folds = plan_folds(segments, 0)
        outcomes = Parallel(n_jobs=self.n_jobs)(
            # the stage's fold job (one BLAS thread); no hand geometry, no motions kept: joint RMSE is the criterion
            delayed(_fold_job)(_FoldJob(i, f, segments, features, {}, ("per_task",), settings, e.min_group_trials,
                                        frozenset(), self.tasks))
            for i, f in enumerate(folds))
        return pd.DataFrame([r for o in outcomes for r in o.rows])

    def scores(self, e: EvaluateConfig, method: str) -> tuple[pd.Series, float]:
        """Joint RMSE (deg) of ``method`` per scored trial (index subject, task, rep; per_task where learned) and
        its median goal error (rad).

        ``method`` may name ``fpca_map_personal``'s rows of one ``k``: ``"fpca_map_personal k=2"``.
        """
        name, _, k = method.partition(" k=")
        if k:
            e = replace(e, personal_k=[int(k)])
        df = self.rows(e, [name])
        ok = df[(df.method == name) & (df.status == "ok")]
        if k:
            ok = ok[ok.personal_k == int(k)]
        return ok.set_index(["subject", "task", "rep"]).joint_rmse_deg, float(ok.goal_error_rad.median())

    def median(self, e: EvaluateConfig, method: str) -> tuple[float, float]:
        """Median joint RMSE (deg) of ``method`` and its median goal error (rad) (:meth:`scores`)."""
        rmse, goal = self.scores(e, method)
        return float(rmse.median()), goal


def beats(a: pd.Series, b: pd.Series, alpha: float = PAIRED_ALPHA) -> bool:
    """Whether the scores ``a`` are closer than ``b`` on the trials both scored: a median paired difference
    below 0 with a paired Wilcoxon p-value below ``alpha``."""
    d = (a - b).dropna()
    if d.size < 2 or not np.any(d != 0.0):
        return False
    return bool(np.median(d) < 0.0 and wilcoxon(d).pvalue < alpha)


def _fmt(value: Any) -> str:
    return "null (Ledoit-Wolf)" if value is None else str(value)


def search(loso: Loso, e: EvaluateConfig, log: Callable[[str], None]) -> tuple[EvaluateConfig, list[dict]]:
    """The coordinate search of the module docstring: the chosen config and one record per setting."""
    records = []
    base_n = len(loso.segments(e))
    for key, values in SEGMENT_CANDIDATES.items():
        scores = {}
        for v in values:
            cand = _set(e, key, v)
            med, n = loso.median(cand, "human_repeat")
            scores[v] = (med, len(loso.segments(cand)))
            log(f"  {key}={v}: human_repeat {med:.3f} deg, {scores[v][1]} segments")
        eligible = {v: s for v, s in scores.items() if s[1] >= base_n} or scores
        best = min(eligible, key=lambda v: eligible[v][0])
        e = _set(e, key, best)
        base_n = scores[best][1]
        records.append({"setting": f"evaluate.{key}",
                        "candidates": ", ".join(f"{v} ({s[0]:.2f}; {s[1]} segments)" for v, s in scores.items()),
                        "chosen": _fmt(best),
                        "criterion": "human_repeat median, among rules keeping the most segments"})
    for key, values, method in METHOD_CANDIDATES:
        per_trial, scores, goal = {}, {}, {}
        for v in values:
            per_trial[v], goal[v] = loso.scores(_set(e, key, v), method)
            scores[v] = float(per_trial[v].median())
            log(f"  {key}={_fmt(v)}: {method} {scores[v]:.3f} deg, goal error {goal[v]:.1e} rad")
        reach = [v for v in values if goal[v] <= MAX_GOAL_ERROR_RAD] or list(values)
        beaten = {v: [u for u in reach if u != v and beats(per_trial[u], per_trial[v])] for v in reach}
        eligible = [v for v in reach if not beaten[v]] or reach
        current = _get(e, key)  # a tie keeps the setting it had (the schema's default, or an earlier choice)
        best = min(eligible, key=lambda v: (scores[v], v != current))
        e = _set(e, key, best)
        records.append({"setting": f"evaluate.{key}",
                        "candidates": ", ".join(f"{_fmt(v)} ({s:.2f}{_why_not(v, reach, beaten)})"
                                                for v, s in scores.items()),
                        "chosen": _fmt(best),
                        "criterion": f"{method} (per_task) median, among candidates no other beats trial by trial"})
    return e, records


def _why_not(v: Any, reach: list[Any], beaten: dict[Any, list[Any]]) -> str:
    """Why candidate ``v`` was not eligible, for the table ("" if it was)."""
    if v not in reach:
        return ", misses the goal"
    if beaten[v]:
        return ", beaten by " + " and ".join(_fmt(u) for u in beaten[v])
    return ""


def _yaml_value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def evaluate_block(e: EvaluateConfig, records: list[dict], note: str) -> str:
    """The ``evaluate:`` block of the dataset config with the chosen settings and their record."""
    seg_keys = [k.split(".", 1)[1] for k in SEGMENT_CANDIDATES]
    lines = ["# The recorded protocol: leave one subject out. The method settings below were chosen by",
             "# leave-one-subject-out on the shipped participants (tools/select_evaluate.py --write, which",
             "# writes this block; the evaluate report repeats evaluate.selection).",
             "evaluate:", "  folds: 0              # leave one subject out",
             f"  n_components: {e.n_components}", f"  shrinkage: {_yaml_value(e.shrinkage)}",
             f"  min_group_trials: {e.min_group_trials}",
             f"  personal_shrinkage: {_yaml_value(e.personal_shrinkage)}",
             f"  personal_between_scale: {_yaml_value(e.personal_between_scale)}",
             "  segments:", *[f"    {k}: {_yaml_value(getattr(e.segments, k))}" for k in seg_keys],
             "  promp:", f"    n_weights_per_dim: {e.promp.n_weights_per_dim}", f"    covariance: {e.promp.covariance}",
             "  dmp:", f"    n_weights_per_dim: {e.dmp.n_weights_per_dim}", f"    alpha_y: {e.dmp.alpha_y}",
             f"    smooth_scaling: {_yaml_value(e.dmp.smooth_scaling)}",
             f"  selection_note: {json.dumps(note)}", "  selection:"]
    for r in records:
        lines.append(f"    - {{setting: {json.dumps(r['setting'])}, candidates: {json.dumps(r['candidates'])}, "
                     f"chosen: {json.dumps(r['chosen'])}, criterion: {json.dumps(r['criterion'])}}}")
    return "\n".join(lines) + "\n"


def write_block(path: Path, block: str) -> None:
    """Replace everything from the block's first comment line (or ``evaluate:``) to the end of ``path``."""
    text = path.read_text()
    for marker in ("# The recorded protocol", "\nevaluate:"):
        i = text.find(marker)
        if i >= 0:
            text = text[: i + (1 if marker.startswith("\n") else 0)]
            break
    path.write_text(text.rstrip("\n") + "\n" + block)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--identify", default=None, help="identify output (default: the one the evaluate stage "
                                                          "of these settings reads)")
    parser.add_argument("--write", action="store_true", help="rewrite the evaluate block of the dataset config")
    parser.add_argument("--json", default=None, help="also write the records to this JSON file")
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("overrides", nargs="*", default=["dataset=ue_adl"])
    args = parser.parse_args()
    cfg = resolve_config(compose_config(["+stage=evaluate", *args.overrides]))
    identify, raw_dir = chosen_inputs(cfg, args.identify, args.overrides, parser)
    start = time.perf_counter()
    loso = Loso(cfg, identify, args.n_jobs, raw_dir)
    # The search starts from the schema's defaults, not from a previous selection.
    e = replace(EvaluateConfig(), segments=SegmentConfig(), folds=0)
    e, records = search(loso, e, lambda line: print(line, flush=True))
    segments = loso.segments(e)
    n_subjects = len({s.key.subject for s in segments})  # the people scored: those with a segment
    note = (f"Each setting was chosen by leave-one-subject-out on the {n_subjects} participants of "
            f"`dataset={cfg.dataset.name}` ({len(segments)} segments), one setting at a time in the "
            "order below, each from the earlier choices (`tools/select_evaluate.py`); the figures are median "
            "joint RMSE (deg).")
    print(f"\n{note}\n")
    print("| setting | candidates tried (median joint RMSE, deg) | chosen | criterion |\n|---|---|---|---|")
    for r in records:
        print(f"| `{r['setting']}` | {r['candidates']} | {r['chosen']} | {r['criterion']} |")
    print(f"\nsearch took {time.perf_counter() - start:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"records": records, "note": note}, indent=1))
    if args.write:
        path = ROOT / "conf" / "dataset" / f"{cfg.dataset.name}.yaml"
        write_block(path, evaluate_block(e, records, note))
        print(f"wrote the evaluate block of {path}")


if __name__ == "__main__":
    main()
