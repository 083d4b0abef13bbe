"""The package's import graph: stages never import each other, the core imports no stage, math does no I/O."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pipeline"

#: Modules of a stage package that read or write files, recordings or figures; every other one is math.
IO_MODULES = {"stage", "recording", "figures", "report", "rrd", "writer", "summary", "recorded_comparison", "importer", "recordings",
              "library", "scripts"}
#: What a math module may not import.
IO_IMPORTS = ("pipeline.core.io", "pipeline.core.rrlog", "pipeline.core.artifacts", "pipeline.core.subject_markers",
              "pipeline.core.subject_stage", "pyarrow.parquet", "rerun", "matplotlib")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module a file imports, at module level or inside functions (absolute names)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import (the package uses absolute imports)"
            found.add(node.module or "")
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


MODULES = {module_name(p): imports_of(p) for p in sorted(PACKAGE.rglob("*.py"))}


def stage_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "stages" else None


def test_the_walk_finds_the_stages() -> None:
    assert {stage_of(m) for m in MODULES} >= {"synth", "calibrate", "identify", "normalize", "fpca", "plan"}


@pytest.mark.parametrize("module", sorted(m for m in MODULES if stage_of(m)))
def test_no_stage_imports_another_stage(module: str) -> None:
    own = stage_of(module)
    others = sorted(i for i in MODULES[module] if stage_of(i) not in (None, own))
    assert not others, f"{module} imports another stage: {others}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith(("pipeline.core", "pipeline.config"))))
def test_core_and_config_import_no_stage(module: str) -> None:
    stages = sorted(i for i in MODULES[module] if i.startswith("pipeline.stages") or i in ("pipeline.runner",))
    assert not stages, f"{module} imports {stages}"


MATH = sorted(m for m in MODULES if stage_of(m) and m.count(".") == 3 and m.rsplit(".", 1)[1] not in IO_MODULES)


def test_math_modules_exist() -> None:
    assert "pipeline.stages.identify.ekf" in MATH and "pipeline.stages.normalize.time_warping" in MATH


@pytest.mark.parametrize("module", MATH)
def test_math_modules_do_no_io(module: str) -> None:
    io = sorted(i for i in MODULES[module] if i.startswith(IO_IMPORTS))
    assert not io, f"{module} is math but imports I/O: {io}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.endswith(".stage")))
def test_stage_modules_hold_only_the_stage_protocol(module: str) -> None:
    path = PACKAGE.parent / (module.replace(".", "/") + ".py")
    tree = ast.parse(path.read_text())
    public = sorted(n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_"))
    assert set(public) <= {"validate", "settings", "upstream", "inputs", "run", "finish"}, f"{module} defines {public} beyond the stage protocol"
