"""Structured configs: the typed schema of every key in ``conf/``.

Hydra validates the composed YAML against :class:`Config` at start-up, so a
misspelt key or a value of the wrong type fails before any work starts, naming
the key. Each stage's options live in a module of their own in this package;
this module assembles them and registers the schema in Hydra's ConfigStore;
:mod:`~pipeline.config.yaml_text` parses the project's other YAML files under
``conf/`` (task scripts, plan scenarios, marker sets).

May import only ``pipeline.core.vocabulary`` (types, enums, errors): the
settings describe the models, they never build one.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import re
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import cast

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from pipeline.config.arm import ArmConfig
from pipeline.config.calibrate import CalibrateConfig
from pipeline.config.checks import require
from pipeline.config.chest import ChestFrameConfig
from pipeline.config.dataset import DatasetConfig
from pipeline.config.evaluate import EvaluateConfig
from pipeline.config.fpca import FpcaConfig
from pipeline.config.identify import IdentifyConfig
from pipeline.config.normalize import NormalizeConfig
from pipeline.config.plan import PlanConfig
from pipeline.config.synth import SynthConfig
from pipeline.config.tracking import TrackingConfig
from pipeline.core.vocabulary.errors import ConfigError


@dataclass
class StageConfig:
    """The stages to run: ``+stage=<name>`` (``all``: every stage in order) or ``+stage=[<name>,<name>,...]``.

    Each ``conf/stage/<name>.yaml`` sets ``name`` and adds itself to ``stages``;
    selecting several files merges them, so ``stages`` lists every chosen stage
    and ``name`` is set here to all of them, comma-separated (``synth,calibrate``).
    """

    name: str = "all"  # the chosen stage(s), comma-separated
    stages: dict[str, bool] = field(default_factory=dict)  # filled by conf/stage/<name>.yaml, one entry per chosen file

    def __post_init__(self) -> None:
        chosen = [name for name, on in self.stages.items() if on]
        # The last chosen file sets ``name``; a file that does not add itself to ``stages`` would
        # otherwise drop the others silently (or be dropped itself).
        if chosen and self.name not in chosen and self.name != ",".join(chosen):
            raise ConfigError(f"conf/stage/{self.name}.yaml does not add itself to `stages` "
                              f"(`stages: {{{self.name}: true}}`), so +stage=[...] would drop stages; "
                              f"the other chosen file(s) add {chosen}")
        if chosen:
            self.name = ",".join(chosen)


@dataclass
class PathsConfig:
    """Where data and run folders live (relative paths are from ``root``)."""

    root: str = "."  # project root; the launch directory by default
    raw: str = "data/raw"  # raw (marker) datasets: <name>/<key>/ per name and settings, <name>/latest the newest
    processed: str = "data/processed"  # stage outputs, one folder per dataset name
    shared: str = "../shared"  # read-only shared material (paper, recorded data)


class RerunTrials(StrEnum):
    """Which trials the recordings show."""

    sample = "sample"  # a few trials spread over subjects and tasks
    all = "all"  # every trial


@dataclass
class RerunConfig:
    """Which trials every stage logs to its ``.rrd`` recording."""

    enabled: bool = True  # write a recording per stage
    trials: RerunTrials = RerunTrials.sample  # sample | all
    sample_size: int = 4  # trials logged in `sample` mode (spread over subjects and tasks)

    def __post_init__(self) -> None:
        require(self.sample_size >= 1, "rerun.sample_size", self.sample_size, "must be >= 1")


#: A Dask scheduler address: ``tcp://host:port`` or ``host:port`` (host a name, an IPv4 or a [bracketed] IPv6).
_SCHEDULER_ADDRESS = re.compile(
    r"^(?:tcp://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):(?P<port>[0-9]{1,5})$"
)


def scheduler_address_ok(address: str) -> bool:
    """Whether ``address`` reads as ``tcp://host:port`` or ``host:port`` with a port in 1-65535."""
    match = _SCHEDULER_ADDRESS.match(address)
    return match is not None and 1 <= int(match["port"]) <= 65535


@dataclass
class ComputeConfig:
    """Parallelism: joblib on one machine, or a Dask cluster.

    With ``scheduler_address`` set, the calibrate and identify stages send
    their subjects to the cluster's workers (which must see the same
    ``data/`` folders); the synth stage always runs on this machine. The
    address is checked at start-up: it must parse, and the scheduler must
    answer within ``connect_timeout_s``.
    """

    n_jobs: int = -1  # joblib workers on this machine (-1: all cores)
    scheduler_address: str | None = None  # e.g. tcp://10.0.0.5:8786 to run on a Dask cluster
    connect_timeout_s: float = 5.0  # how long start-up waits for the scheduler to answer
    worker_timeout_s: float = 60.0  # how long a run waits while the cluster has no worker before it stops
    progress: bool = True  # progress bar on long runs

    def __post_init__(self) -> None:
        require(self.n_jobs >= 1 or self.n_jobs == -1, "compute.n_jobs", self.n_jobs,
                "must be >= 1, or -1 for all cores")
        if self.scheduler_address is not None:
            require(scheduler_address_ok(self.scheduler_address), "compute.scheduler_address", self.scheduler_address,
                    "must be tcp://host:port or host:port (or null to run on this machine)")
        require(self.connect_timeout_s > 0, "compute.connect_timeout_s", self.connect_timeout_s, "must be > 0")
        require(self.worker_timeout_s > 0, "compute.worker_timeout_s", self.worker_timeout_s, "must be > 0")


@dataclass
class CacheConfig:
    """The stage cache: a stage whose output for these settings exists, whole, is not recomputed."""

    enabled: bool = True  # false: recompute every stage (the outputs still go to their keyed folders)
    force: list[str] = field(default_factory=list)  # stages to recompute anyway, e.g. [fpca] or [all]


@dataclass
class Config:
    """Root schema of the pipeline's configuration."""

    stage: StageConfig | None = None  # chosen with +stage=<name>
    seed: int = 0  # seed of every random choice outside dataset generation
    paths: PathsConfig = field(default_factory=PathsConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    chest: ChestFrameConfig = field(default_factory=ChestFrameConfig)
    rerun: RerunConfig = field(default_factory=RerunConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    cache: CacheConfig = field(default_factory=CacheConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    fpca: FpcaConfig = field(default_factory=FpcaConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)


CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def run_id() -> str:
    """What tells apart run folders started in the same second: this process's id.

    ``conf/config.yaml`` names run folders ``<date>/<time>-${pipeline.run_id:}``;
    two runs on one machine never have the same process id at the same time.
    """
    return str(os.getpid())


def register_configs() -> None:
    """Store the schema so ``conf/config.yaml`` can extend it as ``base_config``.

    Also registers the ``pipeline.run_id`` resolver (:func:`run_id`).
    """
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    OmegaConf.register_new_resolver("pipeline.run_id", run_id, use_cache=True, replace=True)


def resolve_config(cfg: DictConfig | Config) -> Config:
    """The typed config objects of a composed config, with every range checked.

    ``OmegaConf.to_object`` builds the dataclasses, so each one's
    ``__post_init__`` check runs here (at start-up): a value out of range
    raises :class:`~pipeline.core.vocabulary.errors.ConfigError` naming its key. Stages
    and the math receive these objects, never the raw config node.
    """
    if isinstance(cfg, Config):
        return cfg
    check_known_keys(cfg)
    return cast(Config, OmegaConf.to_object(cfg))  # a node composed on the schema becomes its dataclass


#: Hints for unknown keys that users reach for (the key they mean).
KEY_HINTS = {"dataset": ("the folder of the recordings is dataset.recorded_dir, "
                         "their marker-set file dataset.markerset",
                         ("root", "dir", "path", "folder", "data", "recorded", "record"))}


def check_known_keys(cfg: DictConfig) -> None:
    """Refuse a key the schema does not have (``+dataset.root=...`` would otherwise be accepted and ignored).

    Hydra's ``+key=value`` adds a key even to a structured config; nothing
    reads it, so a mistyped key would change nothing without a word. Raises
    :class:`ConfigError` naming the key and the closest known keys.
    """

    def walk(node: DictConfig, prefix: str) -> None:
        schema = OmegaConf.get_type(node)
        if not dataclasses.is_dataclass(schema):
            return
        names = [f.name for f in dataclasses.fields(schema)]
        for key in node:
            full = f"{prefix}{key!s}"
            if key not in names:
                close = difflib.get_close_matches(str(key), names, n=3, cutoff=0.6)
                hint, words = KEY_HINTS.get(prefix.rstrip("."), ("", ()))
                extra = [f"did you mean {', '.join(prefix + c for c in close)}?"] if close else []
                if hint and any(w in str(key).lower() for w in words):
                    extra.append(hint)
                raise ConfigError(f"{full} is not a key of the configuration"
                                  + (f" ({'; '.join(extra)})" if extra else "")
                                  + f"; the keys of {prefix.rstrip('.') or 'the root'}: {', '.join(names)}")
            child = node._get_node(key)
            if isinstance(child, DictConfig) and not child._is_missing() and not child._is_none():
                walk(child, f"{full}.")

    walk(cfg, "")


def compose_config(overrides: list[str] | None = None) -> DictConfig:
    """The composed, validated config for command-line style ``overrides``.

    For scripts, notebooks and tests that use the pipeline without its
    command line (no run folder, no logging set-up).
    """
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides or []))


__all__ = [
    "ArmConfig",
    "CacheConfig",
    "CalibrateConfig",
    "ChestFrameConfig",
    "ComputeConfig",
    "Config",
    "DatasetConfig",
    "EvaluateConfig",
    "FpcaConfig",
    "IdentifyConfig",
    "NormalizeConfig",
    "PathsConfig",
    "PlanConfig",
    "RerunConfig",
    "StageConfig",
    "SynthConfig",
    "TrackingConfig",
    "check_known_keys",
    "compose_config",
    "register_configs",
    "resolve_config",
    "run_id",
    "scheduler_address_ok",
]
