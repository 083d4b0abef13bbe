"""The pipeline's stages, in the order ``+stage=all`` runs them.

Each stage is a package; its ``stage`` module holds only the stage protocol
(``validate`` / ``settings`` / ``inputs`` / ``run``, optionally ``upstream`` and
``finish``: see :mod:`pipeline.runner`) and delegates to the pure math modules
beside it, which do no I/O:

========== =========================== ===========================================
stage      paper                       math
========== =========================== ===========================================
synth      recordings (33 x 30 x 3)    ``synth/motion.py``, ``measurement.py``, ...
calibrate  eq. 1-2                     ``calibrate/calibration.py``
identify   eq. 3                       ``identify/ekf.py``
normalize  eq. 4                       ``normalize/time_warping.py``
fpca       eq. 5-8                     ``core/functional_pca.py``
plan       eq. 10-19, Algorithm 1      ``core/trajectory.py`` (eq. 10), ``free_motion.py``,
                                       ``obstacles.py``, ``optimize.py``,
                                       ``incremental.py``, ``core/humanlike.py``
evaluate   beyond the paper            ``segments.py``, ``folds.py``, ``methods.py``,
                                       ``metrics.py``, ``protocol.py``
========== =========================== ===========================================

Stages share only the core (:mod:`pipeline.core`): they never import each other.
The method's math that two stages use lives in the core: the fPCA fit
(``core/functional_pca.py``: fpca, and evaluate's per-fold bases), the
trajectory model of eq. 10 (``core/trajectory.py``: plan and evaluate) and
the smoothness figures (``core/humanlike.py``: plan and evaluate).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType


@dataclass(frozen=True)
class StageSpec:
    """A stage of the pipeline.

    Attributes
    ----------
    name, summary : str
    module : str
        Its stage module (``validate`` / ``settings`` / ``inputs`` / ``run``).
    reads : tuple of str
        The stages whose outputs it reads (their keys enter its own).
    format_version : int
        Version of its output format: bumping it makes every cached output of the stage stale.
    analysis : bool
        It applies the analysis selection (``dataset.task_class``, ``exclude_subjects``); the
        stages before it process every selected subject and task, once for all such selections.
    """

    name: str
    summary: str
    module: str
    reads: tuple[str, ...] = ()
    format_version: int = 1
    analysis: bool = False

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)


#: The stages, in the order ``+stage=all`` runs them.
STAGES: tuple[StageSpec, ...] = (
    StageSpec("synth", "generate the synthetic Phase-Space marker dataset (or import a recorded one)", "pipeline.stages.synth.stage"),
    StageSpec("calibrate", "per-subject calibration of the 14 arm-model parameters (eq. 1-2)", "pipeline.stages.calibrate.stage",
              reads=("synth",)),
    StageSpec("identify", "EKF joint-angle identification of every trial (eq. 3)", "pipeline.stages.identify.stage",
              reads=("synth", "calibrate")),
    StageSpec("normalize", "time normalisation onto a common grid (eq. 4)", "pipeline.stages.normalize.stage",
              reads=("identify",)),
    StageSpec("fpca", "per-joint functional PCA with scikit-fda (eq. 5-8)", "pipeline.stages.fpca.stage",
              reads=("normalize",), analysis=True),
    StageSpec("plan", "planning experiments: free motion, obstacle avoidance, Tables 3-4 (eq. 10-19)", "pipeline.stages.plan.stage",
              reads=("fpca",), analysis=True),
    StageSpec("evaluate", "planned motions against held-out human motion: fPC methods and baselines by subject folds",
              "pipeline.stages.evaluate.stage", reads=("identify", "calibrate"), analysis=True),
)
STAGE_NAMES = tuple(s.name for s in STAGES)
