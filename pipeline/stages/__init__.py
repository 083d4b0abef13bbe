"""The pipeline's stages, in the order ``+stage=all`` runs them.

Each stage is a package; its ``stage`` module holds only the stage protocol
(:class:`Stage`: ``validate`` / ``settings`` / ``upstream`` / ``inputs`` / ``run`` /
``finish``, called by :mod:`pipeline.runner`) and delegates to the pure math
modules beside it, which do no I/O:

========== =========================== ===========================================
stage      paper                       math
========== =========================== ===========================================
synth      recordings (33 x 30 x 3)    ``synth/motion.py``, ``measurement.py``, ...
calibrate  eq. 1-2                     ``calibrate/calibration.py``
identify   eq. 3                       ``identify/ekf.py``
normalize  eq. 4                       ``normalize/time_warping.py``
fpca       eq. 5-8                     ``core/motion/functional_pca.py``
plan       eq. 10-19, Algorithm 1      ``core/motion/trajectory.py`` (eq. 10),
                                       ``free_motion.py``, ``obstacles.py``,
                                       ``optimize.py``, ``incremental.py``,
                                       ``core/motion/humanlike.py``
evaluate   beyond the paper            ``segments.py``, ``folds.py``, ``methods.py``,
                                       ``metrics.py``, ``protocol.py``
========== =========================== ===========================================

Stages share only the core (:mod:`pipeline.core`): they never import each other.
The method's math that two stages use lives in the core: the fPCA fit
(``core/motion/functional_pca.py``: fpca, and evaluate's per-fold bases), the
trajectory model of eq. 10 (``core/motion/trajectory.py``: plan and evaluate)
and the smoothness figures (``core/motion/humanlike.py``: plan and evaluate).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

if TYPE_CHECKING:
    from pipeline.config import Config
    from pipeline.core.runs.context import RunContext


class Stage(Protocol):
    """What a stage module (``pipeline/stages/<stage>/stage.py``) defines: the runner calls these, and nothing else.

    Every function takes the typed config (:class:`pipeline.config.Config`); the runner calls
    ``validate`` for every stage of the run at start-up, then per stage ``upstream``, ``settings``
    and ``inputs`` before any work, and ``run`` (unless the output is cached) and ``finish``
    in pipeline order.
    """

    def validate(self, cfg: Config) -> None:
        """Check what the typed config cannot check alone; raise ConfigError naming the key."""

    def settings(self, cfg: Config) -> dict[str, Any]:
        """The stage's own resolved settings: everything that changes its output (they enter its key)."""

    def upstream(self, cfg: Config) -> tuple[str, ...]:
        """The stages whose outputs it reads for this config (their keys enter its own); most return
        their :attr:`StageSpec.reads`."""

    def inputs(self, cfg: Config, ctx: RunContext) -> list[Path]:
        """The files it reads, each in the output folder of one of its ``upstream`` stages
        (checked before it runs when no stage of the run makes them)."""

    def run(self, cfg: Config, ctx: RunContext) -> None:
        """Do the work: read earlier outputs from ``ctx.stage_dir(<stage>)``, write into ``ctx.out_dir``
        (run files into ``ctx.run_dir``)."""

    def finish(self, cfg: Config, ctx: RunContext) -> None:
        """Called once the output is in place, computed or reused, for what depends on more than the
        stage's settings (synth: the C3D export beside the dataset, its Rerun recording); most do nothing."""


#: The functions of the :class:`Stage` protocol, which :meth:`StageSpec.load` checks a stage module for.
STAGE_FUNCTIONS = ("validate", "settings", "upstream", "inputs", "run", "finish")


@dataclass(frozen=True)
class StageSpec:
    """A stage of the pipeline.

    Attributes
    ----------
    name, summary : str
    module : str
        Its stage module (:class:`Stage`).
    reads : tuple of str
        The stages whose outputs it reads (their keys enter its own), unless its
        ``upstream`` says otherwise for a config.
    format_version : int
        Version of its output format: bumping it makes every cached output of the stage stale.
    analysis : bool
        It applies the analysis selection (``dataset.task_class``, ``exclude_subjects``); the
        stages before it process every selected subject and task, once for all such selections.
    writes_raw : bool
        It writes the raw dataset (one stage does): its output is
        ``data/raw/<dataset>/<key>/`` (:attr:`pipeline.core.runs.context.RunContext.raw_dir`)
        rather than ``<processed>/<stage>/<key>/``, aliased by ``latest`` rather than by the
        selection's tag; every run resolves its key (selections and aliases are checked
        against the dataset); a dataset of the layout before keyed folders is moved aside
        before it runs; and a stage reading it finds it missing by its files (its ``inputs``).
    recording_apart : bool
        Its Rerun recording is not part of its output folder (synth keeps it beside the
        processed outputs and links it in ``finish``): the output's ``output.json`` records
        no ``rerun.*`` settings, and a run asking for other ones does not recompute it.
    """

    name: str
    summary: str
    module: str
    reads: tuple[str, ...] = ()
    format_version: int = 1
    analysis: bool = False
    writes_raw: bool = False
    recording_apart: bool = False

    def load(self) -> Stage:
        """Import the stage module, checked to define every function of :class:`Stage`.

        Raises
        ------
        TypeError
            Naming the module and the first function it lacks.
        """
        module = importlib.import_module(self.module)
        for function in STAGE_FUNCTIONS:
            if not callable(getattr(module, function, None)):
                raise TypeError(f"stage module {self.module} (stage {self.name!r}) defines no {function}(); "
                                f"a stage module defines {', '.join(STAGE_FUNCTIONS)} (pipeline.stages.Stage)")
        return cast(Stage, module)


#: The stages, in the order ``+stage=all`` runs them.
STAGES: tuple[StageSpec, ...] = (
    StageSpec("synth", "generate the synthetic Phase-Space marker dataset (or import a recorded one)",
              "pipeline.stages.synth.stage", writes_raw=True, recording_apart=True),
    StageSpec("calibrate", "per-subject calibration of the 14 arm-model parameters (eq. 1-2)",
              "pipeline.stages.calibrate.stage", reads=("synth",)),
    StageSpec("identify", "EKF joint-angle identification of every trial (eq. 3)", "pipeline.stages.identify.stage",
              reads=("synth", "calibrate")),
    StageSpec("normalize", "time normalisation onto a common grid (eq. 4)", "pipeline.stages.normalize.stage",
              reads=("identify",)),
    StageSpec("fpca", "per-joint functional PCA with scikit-fda (eq. 5-8)", "pipeline.stages.fpca.stage",
              reads=("normalize",), analysis=True),
    StageSpec("plan", "planning experiments: free motion, obstacle avoidance, Tables 3-4 (eq. 10-19)",
              "pipeline.stages.plan.stage", reads=("fpca",), analysis=True),
    StageSpec("evaluate", "planned motions against held-out human motion: fPC methods and baselines by subject folds",
              "pipeline.stages.evaluate.stage", reads=("identify", "calibrate"), analysis=True),
)
STAGE_NAMES = tuple(s.name for s in STAGES)


def _raw_stage() -> StageSpec:
    (raw,) = (s for s in STAGES if s.writes_raw)  # exactly one: RunContext.raw_dir is its output
    return raw


#: The stage that writes the raw dataset (:attr:`StageSpec.writes_raw`).
RAW_STAGE = _raw_stage()


def spec_of(module: str) -> StageSpec:
    """The spec of the stage whose module is ``module`` (a stage module passes its ``__name__``)."""
    for spec in STAGES:
        if spec.module == module:
            return spec
    raise KeyError(f"{module} is not the module of a stage ({', '.join(s.module for s in STAGES)})")
