"""YAML text as Python objects, for the project's YAML files (synth's task scripts, plan's scenarios, marker sets).

Parsing only, no file access, so math modules that take a file's text may use it.
"""

from __future__ import annotations

from typing import Any

import yaml


def parse_yaml(text: str) -> Any:
    """``text`` parsed as YAML: the safe subset, by libyaml's C parser when PyYAML has it.

    Same result as ``yaml.safe_load``, and much faster than its pure-Python
    loader (synth's task scripts are parsed on every start-up); errors are
    ``yaml.YAMLError`` as there.
    """
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
