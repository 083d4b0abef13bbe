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
