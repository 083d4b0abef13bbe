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
    A write that still fails after its retries (a store locked for longer than
    ``lock_timeout_s``) makes the run exit non-zero, naming what was not
    recorded, unless ``required`` is false (then it says so and exits 0).
    """

    enabled: bool = True  # log this run to MLflow
    uri: str | None = None  # any MLflow tracking URI; null: sqlite:///<paths.root>/outputs/mlflow.db
    experiment: str = "pipeline"  # MLflow experiment the runs go to
    required: bool = True  # false: a store that fails (at start or mid-run) is reported, and the run exits 0
    lock_timeout_s: float = 60.0  # how long one write to a locked or failing store is retried, in all
    artifact_max_mb: float = 50.0  # larger run files are logged by reference (a small file naming their path)

    def __post_init__(self) -> None:
        require(self.uri is None or bool(self.uri.strip()), "tracking.uri", self.uri,
                "must be an MLflow tracking URI (or null for the SQLite store under outputs/)")
        require(bool(self.experiment.strip()), "tracking.experiment", self.experiment, "must be a non-empty name")
        require(self.lock_timeout_s > 0, "tracking.lock_timeout_s", self.lock_timeout_s, "must be > 0")
        require(self.artifact_max_mb >= 0, "tracking.artifact_max_mb", self.artifact_max_mb,
                "must be >= 0 (0: every run file by reference)")
