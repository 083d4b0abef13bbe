"""The code version of a stage: its package and the closure of its package imports, read from the files."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest

from pipeline import runner
from pipeline.core.runs.code_version import (
    closure,
    imported_modules,
    module_files,
    scan_fast,
    scan_full,
    stage_code_version,
    stage_files,
)
from pipeline.stages import STAGE_NAMES

PACKAGE = Path(runner.__file__).resolve().parent

#: A small package tree: the stage ``alpha`` reaches core.a -> core.b, core.lazy (in a function),
#: core.sub.rel (relative import), core.typed (under TYPE_CHECKING) and config.opts, not config.other;
#: ``beta`` reaches core.unused.
TREE = {
    "__init__.py": "",
    "core/__init__.py": "",
    "core/a.py": "from pipeline.core.b import VALUE\n",
    "core/b.py": "VALUE = 1\n",
    "core/lazy.py": "def f():\n    return 2\n",
    "core/typed.py": "class T: ...\n",
    "core/unused.py": "X = 3\n",
    "core/sub/__init__.py": "from .rel import R  # a relative import in a package's __init__\n",
    "core/sub/rel.py": "from ..b import VALUE as R\n",
    "config/__init__.py": "",
    "config/opts.py": "N = 4\n",
    "config/other.py": "M = 5\n",
    "stages/__init__.py": "",
    "stages/alpha/__init__.py": "",
    "stages/alpha/stage.py": textwrap.dedent('''\
        """The alpha stage; it does not import pipeline.core.unused (prose, not a statement)."""
        from __future__ import annotations

        from typing import TYPE_CHECKING

        from pipeline.core import a
        from pipeline.config.opts import N
        from . import helper

        if TYPE_CHECKING:
            from pipeline.core.typed import T


        def run() -> int:
            from pipeline.core.lazy import f  # imported on first use
            return f() + a.VALUE + N + helper.H
        '''),
    "stages/alpha/helper.py": "from ...core.sub import R as H\n",
    "stages/beta/__init__.py": "",
    "stages/beta/stage.py": "import pipeline.core.unused\n",
}

ALPHA = [
    "__init__.py", "config/__init__.py", "config/opts.py", "core/__init__.py", "core/a.py", "core/b.py", "core/lazy.py",
    "core/sub/__init__.py", "core/sub/rel.py", "core/typed.py", "stages/__init__.py", "stages/alpha/__init__.py",
    "stages/alpha/helper.py", "stages/alpha/stage.py",
]


def make_tree(root: Path, files: dict[str, str] = TREE) -> Path:
    package = root / "pipeline"
    for rel, text in files.items():
        (package / rel).parent.mkdir(parents=True, exist_ok=True)
        (package / rel).write_text(text)
    return package


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    return make_tree(tmp_path)


def edit(path: Path, line: str = "# edited\n") -> None:
    path.write_text(path.read_text() + line)


def test_the_closure_follows_absolute_relative_lazy_and_type_checking_imports(tree: Path) -> None:
    assert stage_files(tree, "alpha") == ALPHA
    assert stage_files(tree, "beta") == ["__init__.py", "core/__init__.py", "core/unused.py", "stages/__init__.py",
                                         "stages/beta/__init__.py", "stages/beta/stage.py"]


@pytest.mark.parametrize("rel", ["core/b.py", "core/lazy.py", "core/sub/rel.py", "core/sub/__init__.py",
                                 "core/typed.py", "config/opts.py", "stages/alpha/helper.py", "stages/__init__.py",
                                 "__init__.py"])
def test_an_edit_in_the_closure_changes_the_version(tree: Path, rel: str) -> None:
    before = stage_code_version(tree, "alpha")
    edit(tree / rel)
    assert stage_code_version(tree, "alpha") != before


@pytest.mark.parametrize("rel", ["core/unused.py", "stages/beta/stage.py", "config/other.py"])
def test_an_edit_outside_the_closure_keeps_the_version(tree: Path, rel: str) -> None:
    before = stage_code_version(tree, "alpha")
    edit(tree / rel)
    assert stage_code_version(tree, "alpha") == before


def test_a_new_import_adds_its_module(tree: Path) -> None:
    before = stage_code_version(tree, "alpha")
    edit(tree / "stages/alpha/helper.py", "import pipeline.core.unused\n")
    assert "core/unused.py" in stage_files(tree, "alpha")
    assert stage_code_version(tree, "alpha") != before


def test_the_version_depends_on_contents_and_relative_paths_not_on_where_the_tree_is(tmp_path: Path) -> None:
    one, two = make_tree(tmp_path / "one"), make_tree(tmp_path / "two")
    assert stage_code_version(one, "alpha") == stage_code_version(two, "alpha")
    (two / "core/lazy.py").rename(two / "core/lazy2.py")  # same bytes, another file: another version
    edit(two / "stages/alpha/stage.py", "from pipeline.core.lazy2 import f\n")
    edit(one / "stages/alpha/stage.py", "from pipeline.core.lazy2 import f\n")
    assert stage_code_version(one, "alpha") != stage_code_version(two, "alpha")


def test_a_name_defined_in_a_package_is_no_module_and_a_package_shadows_a_module(tree: Path) -> None:
    (tree / "core/__init__.py").write_text("HELPER = 1\n")
    edit(tree / "stages/alpha/stage.py", "from pipeline.core import HELPER\n")
    assert stage_files(tree, "alpha") == ALPHA  # core/__init__.py is in already, as core's package file
    (tree / "core/sub.py").write_text("SHADOWED = 1\n")
    assert module_files(tree)["pipeline.core.sub"] == "core/sub/__init__.py"
    assert "core/sub.py" not in stage_files(tree, "alpha")


def test_an_unknown_stage_is_an_error_naming_its_folder(tree: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"stages/gamma: no stage package 'gamma'"):
        stage_files(tree, "gamma")


def test_an_import_that_does_not_parse_is_an_error_naming_the_file(tree: Path) -> None:
    edit(tree / "core/b.py", "def broken(:\n")  # not an import: hashed as it is (importing it fails at run time)
    before = stage_code_version(tree, "alpha")
    edit(tree / "core/b.py", "from pipeline.core import\n")
    with pytest.raises(SyntaxError) as err:
        stage_files(tree, "alpha")
    assert err.value.filename.endswith("core/b.py") and before


def test_relative_imports_resolve_against_the_package_and_not_above_the_top() -> None:
    source = b"from . import x\nfrom .. import y\nfrom ..m import z\nfrom ..... import w\n"
    assert imported_modules(source, "pipeline.core.sub.rel", False, "pipeline") == {
        "pipeline.core.sub", "pipeline.core.sub.x", "pipeline.core", "pipeline.core.y", "pipeline.core.m",
        "pipeline.core.m.z"}
    # In a package's __init__.py, ``.`` is the package itself.
    assert imported_modules(b"from .rel import R\n", "pipeline.core.sub", True, "pipeline") == {
        "pipeline.core.sub.rel", "pipeline.core.sub.rel.R"}
    assert imported_modules(b"import numpy\nfrom scipy import linalg\n", "pipeline.core.a", False, "pipeline") == set()


@pytest.mark.parametrize("source", [
    "if TYPE_CHECKING: import pipeline.core.b\n",
    "x = 1; import pipeline.core.b\n",
    "try: from pipeline.core import b\nexcept ImportError: pass\n",
    "from pipeline.core \\\n    import b\n",
    "import importlib\nm = importlib.import_module('pipeline.core.b')\n",
    '"""Docstring.\n\nimport order matters here.\n"""\nimport pipeline.core.b\n',
])
def test_forms_the_fast_scan_cannot_vouch_for_go_to_the_full_parse(source: str) -> None:
    assert scan_fast(source.encode()) is None
    found = imported_modules(source.encode(), "pipeline.stages.alpha.stage", False, "pipeline")
    assert {"pipeline.core.b"} <= found or {"pipeline.core", "pipeline.core.b"} <= found


def test_the_fast_scan_reads_multiline_imports_and_skips_prose() -> None:
    source = textwrap.dedent('''\
        """Slow to import, so it is imported lazily (import times: docs/tracking.md, benchmarks/README.md)."""
        from pipeline.core.io.files import (
            read_json,  # a comment
            write_json,
        )
        import pipeline.core.runs.rrlog as rrlog, pipeline.core.vocabulary.errors


        def f():
            # the stage imports it here
            from pipeline.core.runs.store import output_key
            return output_key
        ''').encode()
    fast = scan_fast(source)
    assert fast is not None and sorted(fast) == sorted(scan_full(source))
    assert sorted(fast) == sorted([(0, "pipeline.core.vocabulary.errors", ()),
                                   (0, "pipeline.core.io.files", ("read_json", "write_json")),
                                   (0, "pipeline.core.runs.rrlog", ()),
                                   (0, "pipeline.core.runs.store", ("output_key",))])


def test_the_fast_scan_agrees_with_the_full_parse_on_every_file_of_the_package() -> None:
    vouched = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        source = path.read_bytes()
        fast = scan_fast(source)
        if fast is not None:
            vouched += 1
            assert sorted(fast) == sorted(scan_full(source)), path
    assert vouched >= 0.9 * len(list(PACKAGE.rglob("*.py")))  # the fast path is the common one


def test_closure_of_explicit_roots(tree: Path) -> None:
    assert list(closure(tree, ["core/sub/rel.py"])) == ["__init__.py", "core/__init__.py", "core/b.py",
                                                         "core/sub/__init__.py", "core/sub/rel.py"]
    with pytest.raises(FileNotFoundError, match="not a module"):
        closure(tree, ["core/missing.py"])


# The real package.

@pytest.mark.parametrize("stage", STAGE_NAMES)
def test_every_stage_closure_holds_its_own_package_and_no_other_stage(stage: str) -> None:
    files = stage_files(PACKAGE, stage)
    own = sorted(p.relative_to(PACKAGE).as_posix() for p in (PACKAGE / "stages" / stage).rglob("*.py"))
    assert set(own) <= set(files)
    others = [f for f in files
              if f.startswith("stages/") and f != "stages/__init__.py" and not f.startswith(f"stages/{stage}/")]
    assert not others, f"{stage}'s closure holds other stages' files: {others}"
    assert "runner.py" not in files and "core/runs/code_version.py" not in files
    assert files == sorted(files)
    assert runner.code_version(stage) == stage_code_version(PACKAGE, stage)


def test_plan_closure_leaves_out_identify_and_the_modules_plan_never_imports() -> None:
    files = stage_files(PACKAGE, "plan")
    assert not [f for f in files if f.startswith("stages/identify/")]
    assert {
        "core/motion/trajectory.py", "core/motion/humanlike.py", "core/artifacts/fpca.py", "config/plan.py",
    } <= set(files)
    assert not {"core/subjects/skeleton.py", "core/runs/tracking.py", "core/runs/store.py"} & set(files)


def test_on_a_copy_of_the_package_an_unimported_core_module_leaves_a_stage_valid(tmp_path: Path) -> None:
    copy = tmp_path / "pipeline"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert ("core/motion/humanlike.py" in stage_files(copy, "plan")
            and "core/motion/humanlike.py" not in stage_files(copy, "normalize"))
    before = {s: stage_code_version(copy, s) for s in ("normalize", "plan")}
    assert before == {s: runner.code_version(s) for s in ("normalize", "plan")}
    edit(copy / "core/motion/humanlike.py")
    after = {s: stage_code_version(copy, s) for s in ("normalize", "plan")}
    assert after["normalize"] == before["normalize"] and after["plan"] != before["plan"]


def test_library_versions_are_the_installed_ones_and_enter_the_keys(tmp_path, monkeypatch) -> None:
    from importlib import metadata

    from pipeline.config import resolve_config
    from pipeline.core.runs import code_version as cv
    from pipeline.core.runs.context import RunContext
    from testkit.pipeline_helpers import compose_config, data_overrides

    versions = cv.library_versions()
    assert set(versions) == set(cv.LIBRARIES) and versions["numpy"] == metadata.version("numpy")
    cfg = resolve_config(compose_config(["+stage=fpca", *data_overrides(tmp_path)]))
    ctx = RunContext.from_config(cfg, tmp_path / "run")
    before = runner.stage_outputs(cfg, ctx, ["fpca"])
    assert before["fpca"].description["libraries"] == versions
    assert runner.stage_outputs(cfg, ctx, ["fpca"])["fpca"].key == before["fpca"].key
    monkeypatch.setattr(runner, "library_versions", lambda: {**versions, "scipy": "0.0.1"})
    after = runner.stage_outputs(cfg, ctx, ["fpca"])
    # Every stage reads scipy's numbers.
    assert set(after) == set(before) and all(after[s].key != before[s].key for s in before)
