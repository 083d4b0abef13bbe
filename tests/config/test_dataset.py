"""The dataset keys (pipeline/config/dataset.py): a dataset name is a plain folder name."""

from __future__ import annotations

import pytest

from pipeline.config import compose_config, resolve_config
from pipeline.core.vocabulary.errors import ConfigError


@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "../elsewhere", "a\\b", ""])
def test_a_dataset_name_that_is_not_a_plain_folder_name_fails_at_start_up(name: str) -> None:
    with pytest.raises(ConfigError, match=r"dataset.name must be a plain folder name"):
        resolve_config(compose_config(["+stage=synth", f"dataset.name='{name}'"]))


def test_a_plain_name_is_kept() -> None:
    assert resolve_config(compose_config(["+stage=synth", "dataset.name=my_lab-2"])).dataset.name == "my_lab-2"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("dataset.tasks=[9,101]", r"dataset.tasks has unknown task id\(s\) \[101\]: the synthetic source generates "
                                  r"the paper's tasks 1-30"),
        ("dataset.task_class=kitchen", r"dataset.task_class must be one of intransitive, transitive, tool_mediated"),
        ("dataset.task_class='a b'", r"dataset.task_class must be a task class name"),
        ("dataset.trials=[[1,9,1]]", r"dataset.trials selects recorded trials"),
    ],
)
def test_a_synthetic_dataset_holds_table_5_and_its_full_grid(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        resolve_config(compose_config(["+stage=synth", override]))


def test_named_trials_are_subject_task_rep_triples() -> None:
    recorded = ["+stage=synth", "dataset.source=recorded", "dataset.recorded_dir=x", "dataset.markerset=ue_adl"]
    cfg = resolve_config(compose_config([*recorded, "dataset.tasks=[9,101]", "dataset.trials=[[1,9,1],[2,101,3]]",
                                         "dataset.task_class=kitchen"]))
    assert cfg.dataset.trials == [[1, 9, 1], [2, 101, 3]] and cfg.dataset.task_class == "kitchen"
    with pytest.raises(ConfigError, match=r"dataset.trials\[1\] must be \[subject, task, rep\]"):
        resolve_config(compose_config([*recorded, "dataset.trials=[[1,9,1],[2,101]]"]))
