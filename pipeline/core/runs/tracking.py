"""Experiment tracking: every run and sweep job is an MLflow run.

What a run logs (:class:`RunTracker`):

* name: what ran, the stages and the overrides that chose the settings
  (``all fpca.n_components=8``; where and how it ran, ``paths.*``,
  ``compute.*``, ``tracking.*``, is left out) (:func:`run_name`);
* params: the resolved settings of the run's stages, defaults included, the
  same keys for every run of the same stages: ``seed``, ``dataset.*``,
  ``arm.*``, ``chest.*`` and each stage's own ``<stage>.*``, flattened with
  dots (``fpca.n_components``); nulls are empty, floats have six significant
  digits, lists are ``[a, b]`` (:func:`run_params`);
* metrics: each stage's headline figures, read back from the small tables it
  wrote in its output folder (:func:`stage_metrics`; cached stages too, their
  outputs are there), each stage's wall time ``<stage>.stage_time_s`` and the
  run's ``run.wall_time_s``; the run's start and end times in MLflow are the
  run's own, so its Duration is that wall time;
* tags: ``dataset``, ``stages``, ``output.<stage>`` (the output key it read or
  wrote), ``status.<stage>`` (computed | cached), ``cached`` (the stages
  reused, or ``none``), ``overrides`` (JSON), ``run_dir``,
  ``rerun.recording_id``, and the host, pid and process start of the run
  (``pipeline.host``, ``pipeline.pid``, ``pipeline.process_start``), which let a
  later run tell that a run left ``RUNNING`` was killed;
* artifacts: the run folder's files (recordings, figures, reports, tables,
  ``outputs.json``, the log and the Hydra config) up to
  ``tracking.artifact_max_mb`` each; a larger file is logged as a small
  ``<name>.ref.txt`` naming its path and size, since the artifact store would
  otherwise hold a second copy of it. A ``*.manifest.json`` is logged only
  beside the file (or the whole folder) it describes (:func:`run_artifacts`).

MLflow runs in a helper process started with the run (its slow import then
overlaps the run's own start-up on the other core); the store
must be open (and the experiment created) by the time the first stage starts
work (:meth:`RunTracker.open`), or the run stops (``tracking.required``). A run
with ``tracking.enabled=false`` never starts it. Every write is retried for up
to ``tracking.lock_timeout_s``; what still fails makes the run exit non-zero
with one line naming the store and what was not recorded, or, with
``tracking.required=false``, is said in a warning and the run exits 0. The
metric functions only read Parquet files named by the artifact contracts; they
need no MLflow and serve ``python -m pipeline.runs compare`` as well.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterable
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow.parquet as pq

from pipeline.core.artifacts.calibration import CALIBRATION_FILE
from pipeline.core.artifacts.evaluate import EVALUATE_FOLDER
from pipeline.core.artifacts.evaluate import RESULTS_FILE as EVALUATE_RESULTS
from pipeline.core.artifacts.fpca import VARIANCE_FILE
from pipeline.core.artifacts.joints import TRIALS_FILE
from pipeline.core.artifacts.manifest import MANIFEST_SUFFIX
from pipeline.core.artifacts.plan import PLAN_FOLDER, RESULTS_FILE
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.runs import mlflow_sidecar
from pipeline.core.runs.context import RUN_FILES
from pipeline.core.runs.rrlog import current_recording_id
from pipeline.core.vocabulary.errors import TrackingError

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

#: The stages in run order, then the run itself (the order of metric columns).
STAGE_ORDER = ("synth", "calibrate", "identify", "normalize", "fpca", "plan", "evaluate", "run")
#: The stages (each has a config section of its name).
STAGES = STAGE_ORDER[:-1]
#: The config sections in every run's params besides its stages' own (:func:`run_params`).
COMMON_SECTIONS = ("seed", "dataset", "arm", "chest")
#: Override keys left out of a run's name: where and how it ran, not what (:func:`run_name`).
UNNAMED_OVERRIDES = ("stage", "paths.", "compute.", "tracking.", "hydra.")
#: MLflow's limits on a param value and on a run name (characters).
PARAM_MAX_CHARS, NAME_MAX_CHARS = 6000, 250

#: Run-folder files logged as artifacts (:func:`run_artifacts`).
ARTIFACT_SUFFIXES = (".md", ".png", ".svg", ".html", ".json", ".yaml", ".rrd", ".parquet", ".csv", ".log", ".txt")
REFERENCE_SUFFIX = ".ref.txt"
OPEN_TIMEOUT_S = 120.0  # the helper process must have opened the store by the first stage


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
           "M.mean": float(df.M.mean()), "M.max": float(df.M.max()),
           # The planner's time per scenario (a results column), not the stage's wall time (stage_time_s).
           "scenario_time_s.mean": float(df.runtime_s.mean()), "scenario_time_s.sum": float(df.runtime_s.sum())}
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
    """``+stage=fpca`` -> (``stage``, ``fpca``): an override as a key and a value."""
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


# ---------------------------------------------------------------- what a run is called and logs


def run_stages(cfg: Any) -> list[str]:
    """The stages a config runs, in run order (``+stage=all``: every stage)."""
    stage = getattr(cfg, "stage", None)
    chosen = [name for name, on in dict(getattr(stage, "stages", None) or {}).items() if on]
    if not chosen and stage is not None:
        chosen = [n.strip() for n in str(stage.name).split(",")]
    return list(STAGES) if "all" in chosen else [s for s in STAGES if s in chosen]


def run_name(cfg: Any, overrides: Iterable[str]) -> str:
    """What ran: the chosen stages and the overrides that chose the settings (``all fpca.n_components=8``)."""
    stage = getattr(cfg, "stage", None)
    chosen = [name for name, on in dict(getattr(stage, "stages", None) or {}).items() if on]
    label = ",".join(chosen) or (str(stage.name) if stage is not None else "run")
    named = [o.lstrip("+~") for o in overrides if not param_name(o)[0].startswith(UNNAMED_OVERRIDES)]
    name = " ".join([label, *named])
    return name if len(name) <= NAME_MAX_CHARS else name[:NAME_MAX_CHARS - 3] + "..."


def param_value(value: Any) -> str:
    """A setting as a param: null empty, booleans ``true``/``false``, floats to six significant digits."""
    if value is None:
        return ""
    if isinstance(value, Enum):
        return param_value(value.value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(param_value(v) if v is not None else "null" for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {param_value(v) if v is not None else 'null'}" for k, v in value.items()) + "}"
    return str(value)


def _plain(node: Any) -> Any:
    """A config node as plain Python (dicts, lists, scalars), interpolations resolved."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True, enum_to_str=True)
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        return dataclasses.asdict(node)
    if hasattr(node, "__dict__") and not isinstance(node, Enum):
        return {k: _plain(v) for k, v in vars(node).items()}
    return node


def _flatten(prefix: str, value: Any, out: dict[str, str]) -> None:
    if isinstance(value, dict) and value:
        for key, item in value.items():
            _flatten(f"{prefix}.{key}", item, out)
    else:
        text = param_value(value if value != {} else None)
        out[prefix] = text if len(text) <= PARAM_MAX_CHARS else text[:PARAM_MAX_CHARS - 3] + "..."


def run_params(cfg: Any, stages: Iterable[str]) -> dict[str, str]:
    """The resolved settings of a run: :data:`COMMON_SECTIONS` and each stage's section, flattened with dots.

    Every setting is there, default or not, so every run of the same stages
    logs the same keys and MLflow's compare view has a value for each.
    """
    out: dict[str, str] = {}
    for section in (*COMMON_SECTIONS, *stages):
        node = getattr(cfg, section, None)
        if node is not None or section in COMMON_SECTIONS:
            _flatten(section, _plain(node), out)
    return out


def run_artifacts(run_dir: Path, max_bytes: float) -> tuple[list[tuple[str, str | None]], list[tuple[str, str]]]:
    """The run folder's files to log: (path, artifact folder) to copy, and (artifact name, text) references.

    A file of :data:`ARTIFACT_SUFFIXES` up to ``max_bytes`` is copied; a larger
    one is logged as ``<name>.ref.txt``, naming its path and size. Hidden
    folders other than ``.hydra`` are skipped. A manifest is logged only when
    its file, or every file of its folder, is copied: a manifest without what
    it describes tells the reader nothing.
    """
    files = [p for p in sorted(run_dir.rglob("*"))
             if p.is_file() and p.suffix in ARTIFACT_SUFFIXES
             and not any(part.startswith(".") and part != ".hydra" for part in p.relative_to(run_dir).parts[:-1])]
    manifests = [p for p in files if p.name.endswith(MANIFEST_SUFFIX)]
    described = set(manifests)
    copied, references = [], []
    for path in files:
        if path in described:
            continue
        rel = path.relative_to(run_dir).as_posix()
        size = path.stat().st_size
        if size <= max_bytes:
            copied.append(path)
        else:
            references.append((rel + REFERENCE_SUFFIX, f"{path.resolve()}\n{size} bytes: larger than "
                               f"tracking.artifact_max_mb, so it is not copied into the artifact store\n"))
    copied_set = set(copied)
    for manifest in manifests:
        artifact = manifest.with_name(manifest.name[: -len(MANIFEST_SUFFIX)])
        whole = (artifact in copied_set if artifact.is_file()
                 else artifact.is_dir() and all(p in copied_set for p in artifact.rglob("*") if p.is_file()))
        if whole:
            copied.append(manifest)

    def entry(path: Path) -> tuple[str, str | None]:
        sub = path.parent.relative_to(run_dir).as_posix()
        return str(path), None if sub == "." else sub

    return [entry(p) for p in sorted(copied)], references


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
    import overlaps the run's start instead of adding to it. Opening the store
    there also marks ``KILLED`` the runs that processes which have since ended
    left ``RUNNING`` (:func:`~pipeline.core.runs.mlflow_sidecar.end_stale_runs`).

    Parameters
    ----------
    cfg
        The composed config (``tracking.*``, ``paths.root``, ``stage.*`` and the sections of
        :func:`run_params` are read).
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
        self.lock_timeout_s = float(getattr(cfg.tracking, "lock_timeout_s", 60.0))
        self.artifact_max_bytes = 1e6 * float(getattr(cfg.tracking, "artifact_max_mb", 50.0))
        self.run_dir = Path(run_dir)
        self.overrides = list(overrides)
        self.stages = run_stages(cfg)
        self.name = run_name(cfg, self.overrides)
        self.params = run_params(cfg, self.stages)
        dataset = getattr(getattr(cfg, "dataset", None), "name", None)
        self.dataset = str(dataset) if dataset is not None else ""
        self.run_id: str | None = None
        self._starts: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._t0_ms = time.time_ns() // 1_000_000  # the MLflow run's start: its Duration is the run's wall time
        self._requested = False
        self._sidecar: mlflow_sidecar.Sidecar | None
        if self.enabled:
            assert self.uri is not None  # set when enabled
            self._sidecar = mlflow_sidecar.take()
            self._sidecar.open(self.uri, self.experiment, self.lock_timeout_s)
        else:
            mlflow_sidecar.discard()
            self._sidecar = None

    def _fail(self, message: str) -> None:
        if self._sidecar is not None:  # killed: it could open nothing, and would first finish importing MLflow
            self._sidecar.kill()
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
        tags = {"run_dir": str(self.run_dir), "overrides": json.dumps(self.overrides), "dataset": self.dataset,
                "stages": ",".join(self.stages), **mlflow_sidecar.owner_tags()}
        recording_id = current_recording_id()  # set by the runner before the first stage starts
        if recording_id is not None:
            tags["rerun.recording_id"] = recording_id
        self._sidecar.send({"cmd": "start", "run_name": self.name, "tags": tags, "params": self.params,
                            "start_time": self._t0_ms})
        self._requested = True
        log.info("tracking: MLflow run %r in experiment %r (%s)", self.name, self.experiment, self.uri)

    def _not_recorded(self, answer: dict[str, Any]) -> str:
        """One line: the store, why its writes failed, and what of the run is not in it."""
        what = ", ".join(answer.get("unrecorded") or ["the rest of the run"])
        tried = ""
        if answer.get("attempts"):
            tried = f" after {answer['attempts']} attempts over {self.lock_timeout_s:.0f} s"
        return (f"tracking.uri={self.uri}: writing to the MLflow store failed{tried} "
                f"({answer.get('error') or 'no reason given'}); not recorded: {what}")

    def _report(self, message: str, raise_error: bool) -> None:
        """A tracking failure: an error (TrackingError when ``raise_error``) or, when not required, a warning."""
        if self.required:
            if raise_error:
                raise TrackingError(message + "; the run's outputs are kept (tracking.required=false would "
                                    "finish the run untracked)")
            log.error("tracking: %s", message)
        else:
            log.warning("tracking: %s; the run's outputs are kept and it exits 0 (tracking.required=false)", message)

    def _started(self, raise_error: bool) -> bool:
        """Read the helper's answers to opening the store and starting the run (at the end of the run)."""
        if self.run_id is not None:
            return True
        assert self._sidecar is not None  # close() returns early without one
        ready = self._sidecar.answer(OPEN_TIMEOUT_S)
        if ready.get("ok") and ready.get("ended"):
            log.info("tracking: marked KILLED %d run(s) left RUNNING by processes that have ended: %s",
                     len(ready["ended"]), ", ".join(ready["ended"]))
        started = self._sidecar.answer(OPEN_TIMEOUT_S) if ready.get("ok") else ready
        if not started.get("ok") or not started.get("run_id"):
            if "unrecorded" in started:
                message = self._not_recorded(started)
            else:
                message = started.get("error") or f"tracking.uri={self.uri}: cannot open the MLflow store"
            self._report(message, raise_error)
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

    def results(self, now: float) -> tuple[dict[str, float], dict[str, str]]:
        """The run's metrics and end tags, read from its folder at ``now`` (``time.perf_counter()``)."""
        record = read_record(self.run_dir)
        metrics = record_metrics(record)
        names = list(self._starts)
        for i, name in enumerate(names):
            end = self._starts[names[i + 1]] if i + 1 < len(names) else now
            metrics[f"{name}.stage_time_s"] = end - self._starts[name]
        metrics["run.wall_time_s"] = now - self._t0
        tags = {f"output.{s}": e["key"] for s, e in record.items()}
        tags.update({f"status.{s}": e["status"] for s, e in record.items()})
        tags["cached"] = ",".join(s for s, e in record.items() if e["status"] == "cached") or "none"
        return metrics, tags

    def close(self, status: str = "FINISHED") -> None:
        """Log metrics, tags and artifacts from the run folder and end the MLflow run (FINISHED | FAILED | KILLED).

        A write that still fails after its retries raises TrackingError for a
        FINISHED run when tracking is required (the command line exits
        non-zero); otherwise, and for a run that failed anyway, it is logged.
        """
        if self._sidecar is None:
            return
        if not self._requested:
            self._sidecar.kill()  # the run failed before any stage started: nothing to log
            self._sidecar = None
            return
        raise_error = status == "FINISHED"
        try:
            if not self._started(raise_error):
                return
            now = time.perf_counter()
            metrics, tags = self.results(now)
            artifacts, references = run_artifacts(self.run_dir, self.artifact_max_bytes)
            end_ms = self._t0_ms + round(1000 * (now - self._t0))
            answer = self._sidecar.ask({"cmd": "end", "status": status, "stamp": end_ms, "end_time": end_ms,
                                        "metrics": {k: float(v) for k, v in metrics.items()}, "tags": tags,
                                        "artifacts": artifacts, "texts": references},
                                       OPEN_TIMEOUT_S + 2 * self.lock_timeout_s)
            if not answer.get("ok"):
                self._report(self._not_recorded(answer), raise_error)
                return
            log.info("tracking: MLflow run %r (%s) %s", self.name, self.run_id, status.lower())
        except TrackingError:
            raise
        except Exception as exc:  # noqa: BLE001 - the run's work is done; tracking trouble is reported, not raised
            self._report(f"tracking.uri={self.uri}: logging the run's results failed "
                         f"({mlflow_sidecar.one_line(exc)}); not recorded: metrics, tags, artifacts", raise_error)
        finally:
            if self._sidecar is not None:
                self._sidecar.stop()
            self._sidecar, self.run_id = None, None
