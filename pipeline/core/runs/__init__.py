"""What a run needs beyond the math: keyed outputs, code versions, context, workers, tracking, recordings.

:mod:`~pipeline.core.runs.store` (stage keys, keyed folders, aliases,
temporaries, checksums checked), :mod:`~pipeline.core.runs.housekeeping`
(every output verified, what nothing refers to),
:mod:`~pipeline.core.runs.code_version` (the code an output depends on),
:mod:`~pipeline.core.runs.context` (a run's folders and trial selection),
:mod:`~pipeline.core.runs.parallel` (per-subject work on a process pool or a
Dask cluster), :mod:`~pipeline.core.runs.tracking` and
:mod:`~pipeline.core.runs.mlflow_sidecar` (MLflow), and
:mod:`~pipeline.core.runs.rrlog` (Rerun recordings, one per ``.rrd``). May
import ``pipeline.core.vocabulary``, ``pipeline.config``,
``pipeline.core.io`` and ``pipeline.core.artifacts``; no model or math.
"""
