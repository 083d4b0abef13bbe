"""pipeline.config.yaml_text: the C parser gives what yaml.safe_load gives, and stays safe."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.config.yaml_text import parse_yaml

CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.mark.parametrize("path", sorted(CONF.rglob("*.yaml")), ids=lambda p: p.relative_to(CONF).as_posix())
def test_the_project_files_parse_as_with_safe_load(path: Path) -> None:
    text = path.read_text()
    assert parse_yaml(text) == yaml.safe_load(text)


def test_bad_yaml_and_python_tags_are_yaml_errors() -> None:
    with pytest.raises(yaml.YAMLError):
        parse_yaml("a: [1, 2")
    with pytest.raises(yaml.YAMLError):  # the safe subset: no object construction
        parse_yaml("!!python/object/apply:os.system ['true']")
