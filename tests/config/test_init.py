"""The typed config assembled from conf/ (pipeline/config/__init__.py): the stage selection of every stage file."""

from __future__ import annotations

import itertools

import pytest

from pipeline import runner
from pipeline.config import CONF_DIR, StageConfig, compose_config, resolve_config
from pipeline.core.vocabulary.errors import ConfigError

STAGE_FILES = sorted(p.stem for p in (CONF_DIR / "stage").glob("*.yaml"))


def selected(stages: list[str]) -> list[str]:
    """The stages ``+stage=[...]`` of these files runs, in pipeline order."""
    cfg = resolve_config(compose_config([f"+stage=[{','.join(stages)}]"]))
    return [spec.name for spec in runner.stages_to_run(cfg.stage.name)]


def test_there_is_a_stage_file_per_stage_and_all() -> None:
    assert sorted([*runner.STAGE_NAMES, "all"]) == STAGE_FILES


@pytest.mark.parametrize("name", STAGE_FILES)
def test_each_stage_file_selects_its_stage(name: str) -> None:
    cfg = resolve_config(compose_config([f"+stage={name}"]))
    assert cfg.stage.stages == {name: True}
    expected = list(runner.STAGE_NAMES) if name == "all" else [name]
    assert [spec.name for spec in runner.stages_to_run(cfg.stage.name)] == expected


@pytest.mark.parametrize("pair", list(itertools.combinations(STAGE_FILES, 2)), ids="+".join)
def test_every_pair_of_stage_files_runs_both(pair: tuple[str, str]) -> None:
    expected = list(runner.STAGE_NAMES) if "all" in pair else [n for n in runner.STAGE_NAMES if n in pair]
    assert selected(list(pair)) == expected
    assert selected(list(reversed(pair))) == expected


def test_a_stage_file_that_does_not_add_itself_is_refused() -> None:
    # What +stage=[fpca,evaluate] gave when evaluate.yaml had no `stages:` entry: only evaluate ran.
    with pytest.raises(ConfigError, match=r"conf/stage/evaluate.yaml does not add itself to `stages`"):
        StageConfig(name="evaluate", stages={"fpca": True})
