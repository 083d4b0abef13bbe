"""Experiment tracking options (``tracking.*``): every run and sweep job is an MLflow run."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config.checks import require


@dataclass
class TrackingConfig:
    """Where runs are tracked (MLflow).

    The store is opened (and the experiment created) at start-up, before any
    stage works; a store that cannot be opened stops the run unless
    ``required`` is false (then the run goes on untracked, with a warning).
    """

    enabled: bool = True  # log this run to MLflow
    uri: str | None = None  # any MLflow tracking URI; null: sqlite:///<paths.root>/outputs/mlflow.db
    experiment: str = "pipeline"  # MLflow experiment the runs go to
    required: bool = True  # false: a store that cannot be opened leaves the run untracked (a warning), not stopped

    def __post_init__(self) -> None:
        require(self.uri is None or bool(self.uri.strip()), "tracking.uri", self.uri,
                "must be an MLflow tracking URI (or null for the SQLite store under outputs/)")
        require(bool(self.experiment.strip()), "tracking.experiment", self.experiment, "must be a non-empty name")
