"""Runs side by side: the rows of ``python -m pipeline.runs compare`` (see :mod:`pipeline.runs.__main__`).

A row is one run or sweep job: ``job`` (its folder name, or the MLflow run
name), ``overrides`` (key -> value, ``+stage`` as ``stage``), ``outputs``
(stage -> output key) and ``metrics`` (``<stage>.<name>`` -> value). From a
folder the metrics are recomputed from the stage outputs with the functions
the runs logged them with (:func:`pipeline.core.runs.tracking.record_metrics`), so
no MLflow store is needed; from an experiment name they are read from MLflow.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pipeline.config.yaml_text import parse_yaml
from pipeline.core.runs.mlflow_sidecar import open_client
from pipeline.core.runs.tracking import STAGE_ORDER, param_name, read_record, record_metrics
from pipeline.core.vocabulary.errors import TrackingError

Row = dict[str, Any]


def job_folders(folder: Path) -> list[Path]:
    """The run folders under ``folder`` (``folder`` itself for a single run): those with ``.hydra/overrides.yaml``."""
    return sorted(p.parent.parent for p in folder.rglob(".hydra/overrides.yaml"))


def folder_row(job: Path) -> Row:
    """One run folder's row: its overrides, output keys and metrics (recomputed from its outputs)."""
    overrides = parse_yaml((job / ".hydra" / "overrides.yaml").read_text()) or []
    record = read_record(job)
    return {"job": job.name, "overrides": dict(param_name(o) for o in overrides),
            "outputs": {stage: entry["key"] for stage, entry in record.items()}, "metrics": record_metrics(record)}


def rows_from_folder(folder: Path) -> list[Row]:
    """The rows of every job of a multirun folder (or of one run folder)."""
    jobs = job_folders(folder)
    if not jobs:
        raise TrackingError(f"{folder}: no run in this folder (no <job>/.hydra/overrides.yaml); "
                            "pass a multirun folder, a run folder or an experiment name")
    return [folder_row(job) for job in jobs]


def rows_from_experiment(uri: str, experiment: str) -> list[Row]:
    """The rows of every run of an MLflow experiment (oldest first)."""
    if uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).exists():
        raise TrackingError(f"unknown run {experiment!r}: no such folder, and no MLflow store at {uri}")
    client, _ = open_client(uri, "Default")
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        raise TrackingError(f"unknown run {experiment!r}: no such folder, and no experiment of that name in {uri}")
    rows = []
    runs = client.search_runs([exp.experiment_id], max_results=10_000, order_by=["attributes.start_time DESC"])
    for run in reversed(runs):
        tags = run.data.tags
        overrides = json.loads(tags.get("overrides", "[]"))
        rows.append({"job": run.info.run_name, "overrides": dict(param_name(o) for o in overrides),
                     "outputs": {k[len("output."):]: v for k, v in tags.items() if k.startswith("output.")},
                     "metrics": dict(run.data.metrics), "mlflow_run_id": run.info.run_id,
                     "status": run.info.status})
    return rows


def _metric_order(name: str) -> tuple:
    stage = name.split(".", 1)[0]
    return (STAGE_ORDER.index(stage) if stage in STAGE_ORDER else len(STAGE_ORDER), name)


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    return str(value).replace("|", "\\|")


def markdown(rows: list[Row]) -> str:
    """The rows as a Markdown table: the overrides that differ between jobs, then every metric.

    Overrides every job shares are listed above the table.
    """
    keys = sorted({k for r in rows for k in r["overrides"]})
    varying = [k for k in keys if len({r["overrides"].get(k) for r in rows}) > 1] if len(rows) > 1 else keys
    common = [k for k in keys if k not in varying]
    metrics = sorted({m for r in rows for m in r["metrics"]}, key=_metric_order)
    header = ["job", *varying, *metrics]
    lines = []
    if common:
        lines.append("common overrides: " + ", ".join(f"`{k}={rows[0]['overrides'][k]}`" for k in common) + "\n")
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join("---" for _ in header) + "|")
    for r in rows:
        cells = [r["job"], *(r["overrides"].get(k) for k in varying), *(r["metrics"].get(m) for m in metrics)]
        lines.append("| " + " | ".join(_fmt(c) for c in cells) + " |")
    return "\n".join(lines)
