"""Exceptions with messages that name the file, trial or key at fault."""

from __future__ import annotations


class PipelineError(Exception):
    """Base class of the errors the pipeline reports to the user (exit code 2)."""


class ConfigError(PipelineError):
    """A configuration value is invalid; raised at start-up, before any work."""


class MissingInputError(PipelineError):
    """A stage's input is missing: the message names the stage to run first."""


class DataError(PipelineError):
    """An input file or trial is malformed: the message names the file or trial."""


class StageFailed(PipelineError):
    """A stage could process nothing at all (its rejected table says why)."""


class TrackingError(PipelineError):
    """The experiment-tracking store cannot be opened or a tracked run cannot be read."""


class ClusterError(PipelineError):
    """The Dask cluster cannot run the work: no worker left, the scheduler lost, a job killing workers."""


class DiskFullError(PipelineError):
    """A file could not be written: its file system is full (ENOSPC); the message names the path."""
