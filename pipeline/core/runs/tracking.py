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

MLflow runs in a helper process started with the run (its slow import then
overlaps the run's own start-up on the other core); the store
must be open (and the experiment created) by the time the first stage starts
work (:meth:`RunTracker.open`), or the run stops (``tracking.required``). A run
with ``tracking.enabled=false`` never starts it. The metric functions only
read Parquet files named by the artifact contracts; they need no MLflow and
serve ``python -m pipeline.runs compare`` as well.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow.parquet as pq

from pipeline.core.artifacts.calibration import CALIBRATION_FILE
from pipeline.core.artifacts.evaluate import EVALUATE_FOLDER
from pipeline.core.artifacts.evaluate import RESULTS_FILE as EVALUATE_RESULTS
from pipeline.core.artifacts.fpca import VARIANCE_FILE
from pipeline.core.artifacts.joints import TRIALS_FILE
from pipeline.core.artifacts.plan import PLAN_FOLDER, RESULTS_FILE
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.runs import mlflow_sidecar
from pipeline.core.runs.context import RUN_FILES
from pipeline.core.runs.rrlog import current_recording_id
from pipeline.core.vocabulary.errors import TrackingError

if TYPE_CHECKING:
    import pandas as pd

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
OPEN_TIMEOUT_S = 120.0  # the helper process must have opened the store by the first stage
CLOSE_TIMEOUT_S = 120.0


def default_uri(root: str | Path) -> str:
    """The default store: ``sqlite:///<root>/outputs/mlflow.db``."""
    return f"sqlite:///{(Path(root).expanduser().resolve() / 'outputs' / 'mlflow.db').as_posix()}"


def tracking_uri(cfg: Any) -> str:
    """``tracking.uri``, or the default store under ``paths.root``."""
    return cfg.tracking.uri or default_uri(cfg.paths.root)


# ---------------------------------------------------------------- metrics per stage


def _table(path: Path, columns: list[str] | None = None) -> pd.DataFrame | None:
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
    # One distance per obstacle; a row that failed before its motion was planned has the obstacles but no distances.
    margins = [d - o[3] for ds, obs in zip(df.min_distance_mm, df.obstacles, strict=True)
               if ds is not None and obs is not None and len(ds) for d, o in zip(ds, obs, strict=True)]
    out = {"rows": float(len(df)), "ok": float((df.status == "ok").sum()), "success_rate": float(df.success.mean()),
           "M.mean": float(df.M.mean()), "M.max": float(df.M.max()), "runtime_s.mean": float(df.runtime_s.mean()),
           "runtime_s.sum": float(df.runtime_s.sum())}
    if margins:
        out["clearance_mm.min"] = float(min(margins))
    return out


def _evaluate(folder: Path) -> dict[str, float]:
    df = _table(folder / RUN_FILES / EVALUATE_FOLDER / EVALUATE_RESULTS,
                ["method", "basis", "status", "joint_rmse_deg", "hand_rmse_mm", "closest"])
    if df is None or not len(df):
        return {}
    ok = df[(df.status == "ok") & (df.method != "human")]
    out = {"trials": float((df.method == "human").sum()), "failed": float((df.status == "failed").sum())}
    for (method, basis), g in ok.groupby(["method", "basis"]):
        name = f"{method}.{basis}" if basis else method
        out[f"{name}.joint_rmse_deg.median"] = float(g.joint_rmse_deg.median())
        out[f"{name}.hand_rmse_mm.median"] = float(g.hand_rmse_mm.median())
        out[f"{name}.wins"] = float(g.closest.sum())
    return out


#: One function per stage: its output folder -> headline figures.
STAGE_METRICS: dict[str, Callable[[Path], dict[str, float]]] = {
    "calibrate": _calibrate, "identify": _identify, "fpca": _fpca, "plan": _plan, "evaluate": _evaluate,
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


def check_store(uri: str) -> str | None:
    """What keeps the store at ``uri`` from opening, checked without MLflow (None: no problem seen).

    A SQLite store's folder must be creatable and an existing file must be a
    SQLite database; other URIs are checked by the helper process.
    """
    if not uri.startswith("sqlite:///"):
        return None
    path = Path(uri[len("sqlite:///"):])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            import sqlite3

            with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
                db.execute("PRAGMA schema_version").fetchone()
        elif not os.access(path.parent, os.W_OK):
            return f"tracking.uri={uri}: cannot create the MLflow store in {path.parent} (not writable)"
    except Exception as exc:  # noqa: BLE001 - any failure is the one-line reason
        return f"tracking.uri={uri}: cannot open the MLflow store ({type(exc).__name__}: {exc})"
    return None


class RunTracker:
    """The MLflow run of one pipeline run (or sweep job).

    MLflow runs in a helper process (:class:`~pipeline.core.runs.mlflow_sidecar.Sidecar`) started here, so its
    import overlaps the run's start instead of adding to it.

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
        self.uri: str | None = tracking_uri(cfg) if self.enabled else None
        self.experiment = str(cfg.tracking.experiment)
        self.run_dir = Path(run_dir)
        self.overrides = list(overrides)
        self.settings = {k: _select(cfg, k) for k in KEY_SETTINGS}
        chosen = _select(cfg, "stage.stages") or []
        if len(chosen) > 1:  # +stage=[a,b]: the composed node keeps the last name only
            self.settings["stage.name"] = ",".join(chosen)
        self.run_id: str | None = None
        self._starts: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._requested = False
        self._sidecar: mlflow_sidecar.Sidecar | None
        if self.enabled:
            assert self.uri is not None  # set when enabled
            self._sidecar = mlflow_sidecar.take()
            self._sidecar.open(self.uri, self.experiment)
        else:
            mlflow_sidecar.discard()
            self._sidecar = None

    def _fail(self, message: str) -> None:
        if self._sidecar is not None:
            self._sidecar.stop()
        self._sidecar, self.enabled = None, False
        error = TrackingError(message)
        if self.required:
            raise error
        log.warning("%s; the run goes on untracked (tracking.required=false)", error)

    def open(self) -> None:
        """Check the store opens and ask the helper to start the MLflow run (params logged).

        A SQLite store is checked here, at once (TrackingError if required); the
        helper starts the run while the stages work, and its answer is read at
        :meth:`close`, so MLflow's import never holds up the run.
        """
        if not self.enabled or self._requested or self._sidecar is None:
            return
        assert self.uri is not None  # set when enabled
        problem = check_store(self.uri)
        if problem:
            return self._fail(problem)
        params = dict(param_name(o) for o in self.overrides)
        params.update({f"setting.{k}": v for k, v in self.settings.items()})
        tags = {"run_dir": str(self.run_dir), "overrides": json.dumps(self.overrides)}
        recording_id = current_recording_id()  # set by the runner before the first stage starts
        if recording_id is not None:
            tags["rerun.recording_id"] = recording_id
        self._sidecar.send({"cmd": "start", "run_name": self.run_dir.name, "tags": tags,
                            "params": {k: str(v) for k, v in params.items()}})
        self._requested = True
        log.info("tracking: MLflow run in experiment %r (%s)", self.experiment, self.uri)

    def _started(self) -> bool:
        """Read the helper's answers to opening the store and starting the run (at the end of the run)."""
        if self.run_id is not None:
            return True
        assert self._sidecar is not None  # close() returns early without one
        ready = self._sidecar.answer(OPEN_TIMEOUT_S)
        started = self._sidecar.answer(OPEN_TIMEOUT_S) if ready.get("ok") else ready
        if not started.get("ok"):
            message = started.get("error") or f"tracking.uri={self.uri}: cannot open the MLflow store"
            log.error("tracking: %s", message)
            if self.required:
                raise TrackingError(message)
            return False
        self.run_id = started["run_id"]
        return True

    def stage_started(self, name: str) -> None:
        """Note when a stage starts (its wall time is logged at the end)."""
        self._starts[name] = time.perf_counter()

    def on_start(self, also: Callable[[str], None]) -> Callable[[str], None]:
        """The runner's ``on_start`` hook.

        It opens the store before the first stage, times each stage, then calls ``also(name)``.
        """
        def hook(name: str) -> None:
            self.open()
            self.stage_started(name)
            also(name)
        return hook

    def close(self, status: str = "FINISHED") -> None:
        """Log metrics, tags and artifacts from the run folder and end the MLflow run (FINISHED | FAILED | KILLED)."""
        if self._sidecar is None:
            return
        if not self._requested:
            self._sidecar.kill()  # the run failed before any stage started: nothing to log
            self._sidecar = None
            return
        try:
            if not self._started():
                return
            now = time.perf_counter()
            record = read_record(self.run_dir)
            metrics = record_metrics(record)
            names = list(self._starts)
            for i, name in enumerate(names):
                end = self._starts[names[i + 1]] if i + 1 < len(names) else now
                metrics[f"{name}.runtime_s"] = end - self._starts[name]
            metrics["run.runtime_s"] = now - self._t0
            tags = {f"output.{s}": e["key"] for s, e in record.items()}
            tags.update({f"status.{s}": e["status"] for s, e in record.items()})
            rrds = sorted(str(p) for p in self.run_dir.rglob("*.rrd"))
            tags["rerun.files"] = "\n".join(rrds)[:7000]
            artifacts = []
            for path in sorted(self.run_dir.rglob("*")):
                if path.is_file() and path.suffix in ARTIFACT_SUFFIXES and path.stat().st_size <= ARTIFACT_MAX_BYTES:
                    sub = path.parent.relative_to(self.run_dir).as_posix()
                    artifacts.append((str(path), None if sub == "." else sub))
            answer = self._sidecar.ask({"cmd": "end", "status": status, "stamp": int(time.time() * 1000),
                                        "metrics": {k: float(v) for k, v in metrics.items()}, "tags": tags,
                                        "artifacts": artifacts}, CLOSE_TIMEOUT_S)
            if not answer.get("ok"):
                log.warning("tracking: logging the run's results to %s failed (%s)", self.uri, answer.get("error"))
            log.info("tracking: MLflow run %s %s", self.run_id, status.lower())
        except TrackingError:
            raise
        except Exception as exc:  # noqa: BLE001 - the run's work is done; tracking trouble must not undo it
            log.warning("tracking: logging the run's results to %s failed (%s)", self.uri, exc)
        finally:
            self._sidecar.stop()
            self._sidecar, self.run_id = None, None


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
