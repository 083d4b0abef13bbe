"""Joint motions as functions of time: the fPCA basis, the trajectory model on it and what makes it human-like.

:mod:`~pipeline.core.motion.functional_pca` (eq. 5-8, scikit-fda),
:mod:`~pipeline.core.motion.trajectory` (eq. 10: motions spanned by the basis,
its time map and derivatives), :mod:`~pipeline.core.motion.humanlike` (jerk,
smoothness, bell-shaped speeds) and :mod:`~pipeline.core.motion.records` (the
basis, scores and plan results the stages exchange, as plain arrays). May
import ``pipeline.core.vocabulary``, ``pipeline.config`` and
``pipeline.core.arm``; math, no I/O.
"""
