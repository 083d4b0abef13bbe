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


def key_lines(text: str) -> dict[str, int]:
    """The line (1-based) of every key and list item of a YAML document, by its dotted path.

    ``segments.forearm.markers`` is the line of that key, ``segments.forearm.markers[1]`` that of the list's
    second item: error messages that name a key can then name its line too. Text that does not parse gives
    an empty mapping (its parse error names the line itself).
    """
    try:
        root = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError:
        return {}
    lines: dict[str, int] = {}

    def walk(node: yaml.Node, path: str) -> None:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                child = f"{path}.{key.value}" if path else str(key.value)
                lines.setdefault(child, key.start_mark.line + 1)
                walk(value, child)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                lines.setdefault(f"{path}[{i}]", item.start_mark.line + 1)
                walk(item, f"{path}[{i}]")

    if root is not None:
        walk(root, "")
    return lines
