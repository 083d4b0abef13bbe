"""The package's import graph.

No circle, stages apart, the core's packages layered, config free of models, math without I/O.

Every import counts, wherever it stands: at module level, inside a function
(lazy imports) and under ``if TYPE_CHECKING:`` (annotations).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pipeline"

#: Modules of a stage package that read or write files, recordings or figures; every other one is math.
IO_MODULES = {"stage", "recording", "figures", "report", "writer", "summary", "recorded_comparison", "importer",
              "formats", "library", "scripts"}
#: What math may not import: the core's file, artifact, run and subject packages, Parquet, Rerun, matplotlib.
IO_IMPORTS = ("pipeline.core.io", "pipeline.core.artifacts", "pipeline.core.runs", "pipeline.core.subjects",
              "pyarrow.parquet", "rerun", "matplotlib")
#: The core's packages that are math (no I/O).
MATH_PACKAGES = ("pipeline.core.vocabulary", "pipeline.core.arm", "pipeline.core.markers", "pipeline.core.motion")
#: Command-line packages beside the stages (``python -m pipeline.<name>``): they read files and runs, so they sit
#: on top, imported by no core, config or stage module.
CLI_PACKAGES = ("pipeline.runs", "pipeline.recorded_check", "pipeline.markerset")
#: What each layer of the core (and config) may import of the package: the layers beneath it.
ALLOWED = {
    "pipeline.core.vocabulary": set(),
    "pipeline.config": {"pipeline.core.vocabulary"},
    "pipeline.core.arm": {"pipeline.core.vocabulary"},
    "pipeline.core.io": {"pipeline.core.vocabulary"},
    "pipeline.core.markers": {"pipeline.core.vocabulary", "pipeline.config", "pipeline.core.arm"},
    "pipeline.core.motion": {"pipeline.core.vocabulary", "pipeline.config", "pipeline.core.arm"},
    "pipeline.core.artifacts": {"pipeline.core.vocabulary", "pipeline.config", "pipeline.core.io", "pipeline.core.arm",
                                "pipeline.core.markers", "pipeline.core.motion"},
    "pipeline.core.runs": {"pipeline.core.vocabulary", "pipeline.config", "pipeline.core.io",
                           "pipeline.core.artifacts"},
    "pipeline.core.subjects": {"pipeline.core.vocabulary", "pipeline.config", "pipeline.core.io",
                               "pipeline.core.arm", "pipeline.core.markers", "pipeline.core.artifacts",
                               "pipeline.core.runs"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


FILES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(path: Path) -> set[str]:
    """Every pipeline module or outside name a file imports (absolute names; ``from p import m`` of a module is m)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import (the package uses absolute imports)"
            module = node.module or ""
            found.add(module)
            found.update(f"{module}.{a.name}" for a in node.names if f"{module}.{a.name}" in FILES)
    return found


MODULES = {name: imports_of(path) for name, path in FILES.items()}


def internal(module: str) -> set[str]:
    """The pipeline modules ``module`` imports."""
    return {i for i in MODULES[module] if i in FILES and i != module}


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[:2] == ["pipeline", "config"]:
        return "pipeline.config"
    if parts[:2] == ["pipeline", "core"] and len(parts) > 2:
        return ".".join(parts[:3])
    return None


def stage_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "stages" else None


def import_cycles() -> list[list[str]]:
    """Every strongly connected set of modules of more than one (Tarjan), each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(internal(v)):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in sorted(FILES):
        if module not in index:
            visit(module)
    return cycles


def test_the_walk_finds_the_stages_and_the_core_packages() -> None:
    assert {stage_of(m) for m in MODULES} >= {"synth", "calibrate", "identify", "normalize", "fpca", "plan", "evaluate"}
    assert {layer_of(m) for m in MODULES} - {None} == set(ALLOWED)


def test_the_cycle_finder_finds_a_cycle() -> None:
    saved = dict(MODULES)
    try:
        MODULES["pipeline.core.vocabulary.types"] = MODULES["pipeline.core.vocabulary.types"] | {
            "pipeline.core.arm.geometry"}
        assert any("pipeline.core.arm.geometry" in c for c in import_cycles())
    finally:
        MODULES.clear()
        MODULES.update(saved)


def test_no_import_circle() -> None:
    assert import_cycles() == []


@pytest.mark.parametrize("module", sorted(m for m in MODULES if stage_of(m)))
def test_no_stage_imports_another_stage(module: str) -> None:
    own = stage_of(module)
    others = sorted(i for i in MODULES[module] if stage_of(i) not in (None, own))
    assert not others, f"{module} imports another stage: {others}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer_of(m)))
def test_core_layers_import_only_the_layers_beneath(module: str) -> None:
    own = layer_of(module)
    assert own is not None
    wrong = sorted(i for i in MODULES[module] if i.startswith("pipeline") and layer_of(i) != own
                   and layer_of(i) not in ALLOWED[own])
    assert not wrong, f"{module} ({own}) imports {wrong}; it may import {sorted(ALLOWED[own])}"


MATH = sorted(m for m in MODULES if (stage_of(m) and m.count(".") == 3 and m.rsplit(".", 1)[1] not in IO_MODULES)
              or m.startswith(MATH_PACKAGES))


def test_math_modules_exist() -> None:
    assert {"pipeline.stages.identify.ekf", "pipeline.stages.normalize.time_warping", "pipeline.core.arm.kernel",
            "pipeline.core.markers.rigid", "pipeline.core.motion.functional_pca"} <= set(MATH)


@pytest.mark.parametrize("module", MATH)
def test_math_modules_do_no_io(module: str) -> None:
    io = sorted(i for i in MODULES[module] if i.startswith(IO_IMPORTS))
    assert not io, f"{module} is math but imports I/O: {io}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if stage_of(m) and m.endswith(".stage")))
def test_stage_modules_hold_only_the_stage_protocol(module: str) -> None:
    tree = ast.parse(FILES[module].read_text())
    public = sorted(n.name for n in tree.body
                    if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_"))
    assert set(public) <= {"validate", "settings", "upstream", "inputs", "run", "finish"}, (
        f"{module} defines {public} beyond the stage protocol")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer_of(m) or stage_of(m)))
def test_no_core_or_stage_module_imports_a_command_line_package(module: str) -> None:
    wrong = sorted(i for i in MODULES[module] if i.startswith(CLI_PACKAGES))
    assert not wrong, f"{module} imports the command-line package(s) {wrong}"


def test_the_command_line_packages_exist() -> None:
    assert {p for p in CLI_PACKAGES if f"{p}.__main__" in MODULES} == set(CLI_PACKAGES)
