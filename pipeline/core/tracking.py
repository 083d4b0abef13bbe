"""Experiment tracking: every run and sweep job is an MLflow run.

What a run logs (:class:`RunTracker`):

* params: the job's Hydra overrides (``+stage=fpca`` as ``stage``) and a few
  key settings (:data:`KEY_SETTINGS`, as ``setting.<key>``);
* metrics: each stage's headline figures, read back from the small tables it
  wrote in its output folder (:func:`stage_metrics`; cached stages too, their
  outputs are there), and each stage's wall time;
* tags: ``output.<stage>`` (the output key it read or wrote), ``status.<stage>``
  (computed | cached), ``overrides`` (JSON), ``run_dir``,
  ``rerun.recording_id`` and ``rerun.files`` (the run's ``.rrd`` paths, not
  the files);
* artifacts: the run folder's small files (reports, figures, ``outputs.json``,
  the Hydra config).

The store is opened (and the experiment created) by :meth:`RunTracker.open`
before the first stage starts work. MLflow is imported only then, so a run
with ``tracking.enabled=false`` never pays for it. The metric functions only
read Parquet files named by the artifact contracts; they need no MLflow and
serve ``python -m pipeline.runs compare`` as well.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from pipeline.core.artifacts.calibration import CALIBRATION_FILE
from pipeline.core.artifacts.fpca import VARIANCE_FILE
from pipeline.core.artifacts.joints import TRIALS_FILE
from pipeline.core.artifacts.plan import PLAN_FOLDER, RESULTS_FILE
from pipeline.core.context import RUN_FILES
from pipeline.core.errors import TrackingError
from pipeline.core.rejections import rejected_file
from pipeline.core.rrlog import run_recording_id

log = logging.getLogger(__name__)

#: Settings logged as ``setting.<key>`` params besides the overrides.
KEY_SETTINGS = ("stage.name", "seed", "dataset.name", "dataset.subjects", "dataset.tasks", "dataset.reps",
                "dataset.task_class", "dataset.exclude_subjects", "fpca.n_components", "fpca.representation",
                "plan.task", "plan.obstacles", "plan.placement", "plan.variant", "plan.smax")

#: The stages in run order (the order of metric columns).
STAGE_ORDER = ("synth", "calibrate", "identify", "normalize", "fpca", "plan", "run")

#: Run-folder files logged as artifacts (small ones only).
ARTIFACT_SUFFIXES = (".md", ".png", ".json", ".yaml")
ARTIFACT_MAX_BYTES = 5_000_000


def default_uri(root: str | Path) -> str:
    """The default store: ``sqlite:///<root>/outputs/mlflow.db``."""
    return f"sqlite:///{(Path(root).expanduser().resolve() / 'outputs' / 'mlflow.db').as_posix()}"


def tracking_uri(cfg: Any) -> str:
    """``tracking.uri``, or the default store under ``paths.root``."""
    return cfg.tracking.uri or default_uri(cfg.paths.root)


# ---------------------------------------------------------------- metrics per stage


def _table(path: Path, columns: list[str] | None = None):
    return pq.read_table(path, columns=columns).to_pandas() if path.exists() else None


def _rejections(stage: str, folder: Path) -> dict[str, float]:
    path = folder / rejected_file(stage)
    return {"rejected": float(pq.read_metadata(path).num_rows)} if path.exists() else {}


def _calibrate(folder: Path) -> dict[str, float]:
    df = _table(folder / CALIBRATION_FILE, ["residual_rms_mm", "n_outliers"])
    if df is None or not len(df):
        return {}
    return {"subjects": float(len(df)), "residual_rms_mm.mean": float(df.residual_rms_mm.mean()),
            "residual_rms_mm.max": float(df.residual_rms_mm.max()), "outliers": float(df.n_outliers.sum())}


def _identify(folder: Path) -> dict[str, float]:
    df = _table(folder / TRIALS_FILE, ["innovation_rms_mm", "residual_rms_mm", "n_gated", "accepted"])
    if df is None or not len(df):
        return {}
    return {"trials": float(len(df)), "accepted": float(df.accepted.sum()),
            "innovation_rms_mm.median": float(df.innovation_rms_mm.median()),
            "residual_rms_mm.median": float(df.residual_rms_mm.median()),
            "residual_rms_mm.max": float(df.residual_rms_mm.max()), "gated_samples": float(df.n_gated.sum())}


def _fpca(folder: Path) -> dict[str, float]:
    df = _table(folder / VARIANCE_FILE, ["joint", "component", "explained_variance_ratio"])
    if df is None or not len(df):
        return {}
    df = df.sort_values(["joint", "component"])
    cumulative = df.groupby("joint").explained_variance_ratio.cumsum()
    by_count = cumulative.groupby(df.component).mean()  # mean over joints of the variance of the first k components
    return {f"explained_variance.k{int(k)}": float(v) for k, v in by_count.items()}


def _plan(folder: Path) -> dict[str, float]:
    df = _table(folder / RUN_FILES / PLAN_FOLDER / RESULTS_FILE,
                ["status", "success", "M", "min_distance_mm", "obstacles", "runtime_s"])
    if df is None or not len(df):
        return {}
    margins = [d - o[3] for ds, obs in zip(df.min_distance_mm, df.obstacles) if ds is not None and obs is not None
               for d, o in zip(ds, obs)]
    out = {"rows": float(len(df)), "ok": float((df.status == "ok").sum()), "success_rate": float(df.success.mean()),
           "M.mean": float(df.M.mean()), "M.max": float(df.M.max()), "runtime_s.mean": float(df.runtime_s.mean()),
           "runtime_s.sum": float(df.runtime_s.sum())}
    if margins:
        out["clearance_mm.min"] = float(min(margins))
    return out


#: One function per stage: its output folder -> headline figures.
STAGE_METRICS: dict[str, Callable[[Path], dict[str, float]]] = {
    "calibrate": _calibrate, "identify": _identify, "fpca": _fpca, "plan": _plan,
}


def stage_metrics(stage: str, folder: str | Path) -> dict[str, float]:
    """The headline figures of ``stage`` from its output folder, keyed ``<stage>.<name>`` (finite values only)."""
    folder = Path(folder)
    values = {**STAGE_METRICS.get(stage, lambda _: {})(folder), **_rejections(stage, folder)}
    return {f"{stage}.{k}": v for k, v in values.items() if math.isfinite(v)}


def record_metrics(record: dict[str, dict[str, str]]) -> dict[str, float]:
    """The metrics of every stage of a run's ``outputs.json`` record."""
    metrics: dict[str, float] = {}
    for stage, entry in record.items():
        if stage != "synth":
            metrics.update(stage_metrics(stage, entry["folder"]))
    return metrics


def read_record(run_dir: str | Path) -> dict[str, dict[str, str]]:
    """A run folder's ``outputs.json`` (empty when no stage got that far)."""
    path = Path(run_dir) / "outputs.json"
    return json.loads(path.read_text()) if path.exists() else {}


def param_name(override: str) -> tuple[str, str]:
    """``+stage=fpca`` -> (``stage``, ``fpca``): an override as an MLflow param."""
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


# ---------------------------------------------------------------- the tracked run


@contextmanager
def _store_lock(uri: str) -> Iterator[None]:
    """Serialise opening a SQLite store: parallel sweep jobs would otherwise race to create its tables."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    lock = Path(uri[len("sqlite:///"):]).with_suffix(".lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        handle = open(lock, "a")
    except OSError:
        yield  # the store's folder is unusable: opening it reports that
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def open_client(uri: str, experiment: str):
    """An MLflow client on ``uri`` and the id of ``experiment`` (created if new); TrackingError if it fails."""
    with _store_lock(uri):
        return _open_client(uri, experiment)


def _open_client(uri: str, experiment: str):
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")  # an unreachable server fails at once
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    try:
        from mlflow.exceptions import MlflowException
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=uri)
        exp = client.get_experiment_by_name(experiment)
        if exp is not None:
            return client, exp.experiment_id
        location = None
        if uri.startswith("sqlite:///"):
            location = (Path(uri[len("sqlite:///"):]).parent / "mlartifacts" / experiment).resolve().as_uri()
        try:
            return client, client.create_experiment(experiment, artifact_location=location)
        except MlflowException:  # another sweep job created it meanwhile
            exp = client.get_experiment_by_name(experiment)
            if exp is None:
                raise
            return client, exp.experiment_id
    except Exception as exc:  # noqa: BLE001 - any failure to open the store is reported in one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        raise TrackingError(f"tracking.uri={uri}: cannot open the MLflow store ({type(exc).__name__}: {first}); "
                            "fix the URI, or set tracking.enabled=false (or tracking.required=false to run "
                            "untracked when it fails)") from None


class RunTracker:
    """The MLflow run of one pipeline run (or sweep job).

    Parameters
    ----------
    cfg
        The composed config (``tracking.*``, ``paths.root`` and :data:`KEY_SETTINGS` are read).
    run_dir : path
        The run's folder.
    overrides : list of str
        The job's Hydra overrides (``HydraConfig.get().overrides.task``).
    """

    def __init__(self, cfg: Any, run_dir: str | Path, overrides: list[str]) -> None:
        self.enabled = bool(cfg.tracking.enabled)
        self.required = bool(cfg.tracking.required)
        self.uri = tracking_uri(cfg) if self.enabled else None
        self.experiment = str(cfg.tracking.experiment)
        self.run_dir = Path(run_dir)
        self.overrides = list(overrides)
        self.settings = {k: _select(cfg, k) for k in KEY_SETTINGS}
        self.client = None
        self.run_id: str | None = None
        self._starts: dict[str, float] = {}
        self._t0 = time.perf_counter()

    def open(self) -> None:
        """Open the store and start the MLflow run (params logged); TrackingError when it cannot, if required."""
        if not self.enabled or self.client is not None:
            return
        try:
            client, experiment_id = open_client(self.uri, self.experiment)
        except TrackingError as exc:
            if self.required:
                raise
            log.warning("%s; the run goes on untracked (tracking.required=false)", exc)
            self.enabled = False
            return
        from mlflow.entities import Param

        params = dict(param_name(o) for o in self.overrides)
        params.update({f"setting.{k}": v for k, v in self.settings.items()})
        run = client.create_run(experiment_id, run_name=self.run_dir.name, tags={
            "run_dir": str(self.run_dir), "overrides": json.dumps(self.overrides),
            "rerun.recording_id": run_recording_id(self.run_dir)})
        client.log_batch(run.info.run_id, params=[Param(k, str(v)[:6000]) for k, v in params.items()])
        self.client, self.run_id = client, run.info.run_id
        log.info("tracking: MLflow run %s in experiment %r (%s)", self.run_id, self.experiment, self.uri)

    def stage_started(self, name: str) -> None:
        """Note when a stage starts (its wall time is logged at the end)."""
        self._starts[name] = time.perf_counter()

    def on_start(self, also: Callable[[str], None]) -> Callable[[str], None]:
        """The runner's ``on_start`` hook: open the store before the first stage, time each stage, then ``also(name)``."""
        def hook(name: str) -> None:
            self.open()
            self.stage_started(name)
            also(name)
        return hook

    def close(self, status: str = "FINISHED") -> None:
        """Log metrics, tags and artifacts from the run folder and end the MLflow run (FINISHED | FAILED | KILLED)."""
        if self.client is None or self.run_id is None:
            return
        from mlflow.entities import Metric, RunTag

        try:
            now = time.perf_counter()
            record = read_record(self.run_dir)
            metrics = record_metrics(record)
            names = list(self._starts)
            for i, name in enumerate(names):
                end = self._starts[names[i + 1]] if i + 1 < len(names) else now
                metrics[f"{name}.runtime_s"] = end - self._starts[name]
            metrics["run.runtime_s"] = now - self._t0
            stamp = int(time.time() * 1000)
            tags = {f"output.{s}": e["key"] for s, e in record.items()}
            tags.update({f"status.{s}": e["status"] for s, e in record.items()})
            rrds = sorted(str(p) for p in self.run_dir.rglob("*.rrd"))
            tags["rerun.files"] = "\n".join(rrds)[:7000]
            self.client.log_batch(self.run_id, metrics=[Metric(k, v, stamp, 0) for k, v in metrics.items()],
                                  tags=[RunTag(k, v) for k, v in tags.items()])
            for path in sorted(self.run_dir.rglob("*")):
                if (path.is_file() and path.suffix in ARTIFACT_SUFFIXES and path.stat().st_size <= ARTIFACT_MAX_BYTES):
                    sub = path.parent.relative_to(self.run_dir).as_posix()
                    self.client.log_artifact(self.run_id, str(path), None if sub == "." else sub)
        except Exception as exc:  # noqa: BLE001 - the run's work is done; tracking trouble must not undo it
            log.warning("tracking: logging the run's results to %s failed (%s)", self.uri, exc)
        finally:
            try:
                self.client.set_terminated(self.run_id, status)
            except Exception as exc:  # noqa: BLE001
                log.warning("tracking: could not end MLflow run %s (%s)", self.run_id, exc)
            self.client = None


def _select(cfg: Any, key: str) -> Any:
    node = cfg
    for part in key.split("."):
        node = getattr(node, part, None) if node is not None else None
    if node is not None and not isinstance(node, (str, int, float, bool)):
        try:
            node = list(node)
        except TypeError:
            node = str(node)
    return node
