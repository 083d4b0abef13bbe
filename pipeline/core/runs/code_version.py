"""The code a stage's output depends on: its package and the package modules it imports, found by reading them.

A stage's output key (:func:`pipeline.core.runs.store.output_key`) holds a hash of
the code that computed it, so an output made by other code is never reused as
if these settings had made it. That code is the stage package's own ``.py``
files (``pipeline/stages/<stage>/**.py``) and the transitive closure of the
package modules (``pipeline.*``) they import: an edit to a module the stage
never imports (another stage's, or a core module it does not use) leaves its
outputs valid.

The closure follows every ``import`` and ``from ... import`` statement of a
file, wherever it stands: at module level, inside functions (the stages
import their heavy modules lazily, in ``run``), under ``if`` / ``try`` and
``if TYPE_CHECKING:`` (counted too: conservative, and such a module is
usually in the closure anyway). Relative imports are resolved against the
importing module's package; ``from pipeline.core.runs import rrlog`` counts
``core/runs/rrlog.py`` when ``rrlog`` is a submodule (else it is a name defined
in the package's ``__init__.py``, which is counted); ``importlib.import_module``
with a literal ``"pipeline...."`` name counts too. Importing a module runs
the ``__init__.py`` of every package on its path, so those are counted (and
their own imports followed). Third-party modules are not followed: their
versions are the environment's, not this package's code, and enter the key
on their own (:func:`library_versions`).

The config schema (``pipeline/config``) follows the same rule, the
consistent one: a stage's resolved settings are already in its key (its
``settings()``), so a config module counts only when it is in the closure,
for the code it holds (defaults, ``__post_init__`` checks, helpers such as
``PlanConfig.window``). Every stage imports ``pipeline.config``, whose
``__init__.py`` imports every config module, so all of them are in every
closure. Data files a stage reads (task scripts, scenario tables, marker
sets) are not code: their paths come from the config, so the stage's
``settings()`` holds their content (or its hash).

Why read the files instead of importing them or using the standard library's
:mod:`modulefinder`: this runs at every start-up, for every stage of the run.
Importing would cost seconds (scikit-fda, numba, rerun) and would see only
the imports that ran. ``modulefinder`` compiles each module and scans its
bytecode (nested functions included), but it follows every import to its
file, the third-party ones too (a stage's closure would take in the whole
scientific stack), looks them up on ``sys.path``, so it cannot be pointed at
another copy of the tree, and it fails on a namespace package (whose
``spec.loader`` is None). Here only this package's files are read and names
resolve against the given folder. Each file's import statements are found
from its ``import`` words and parsed on their own (:func:`scan_fast`); a file
where that cannot vouch for every import (an ``import`` after a ``:`` or a
``;``, a literal ``import_module`` call, a docstring line that starts with
"import") is parsed whole with :func:`ast.parse` (:func:`scan_full`), which
is much slower but sees every statement.

The libraries whose numbers a stage output holds (numpy, scipy, scikit-fda,
...: :data:`LIBRARIES`) enter every key by their installed versions, so an
upgrade that could change a result by a rounding recomputes the outputs
instead of serving ones that a fresh run would no longer reproduce bit for
bit. Every stage's key holds the whole list: a stage's results also depend on
libraries it reaches only through another (scikit-fda through scikit-learn
and scipy), which an import scan does not see.

The result is deterministic: files are hashed in the sorted order of their
posix paths relative to the package folder, each as its path and its bytes.
"""

from __future__ import annotations

import ast
import hashlib
import os
import re
from collections.abc import Sequence
from functools import lru_cache
from importlib import metadata
from pathlib import Path


def module_files(package: Path) -> dict[str, str]:
    """Every module of the package folder ``package``: dotted name -> posix path relative to ``package``.

    ``pipeline/core/io/files.py`` is ``pipeline.core.io.files``; a package is its
    ``__init__.py``, and shadows a module ``x.py`` beside a folder ``x/``, as
    in Python's import system. Folders without an ``__init__.py`` are
    namespace packages: their modules count, the folder has no file.
    """
    index: dict[str, str] = {}
    inits: dict[str, str] = {}
    top = package.name
    for folder, dirs, files in os.walk(package):
        # no .hidden or other non-package names
        dirs[:] = sorted(d for d in dirs if d.isidentifier() and d != "__pycache__")
        rel = Path(folder).relative_to(package).as_posix()
        prefix = "" if rel == "." else rel + "/"
        dotted = top if rel == "." else f"{top}.{rel.replace('/', '.')}"
        for file in files:
            if file.endswith(".py") and file[:-3].isidentifier():
                if file == "__init__.py":
                    inits[dotted] = prefix + file
                else:
                    index[f"{dotted}.{file[:-3]}"] = prefix + file
    return index | inits


#: What may stand before the keyword ``import`` on the first line of a ``from`` statement.
_FROM_MODULE = re.compile(rb"from[ \t]+[.\w]+")
_FROM_WORD = re.compile(rb"\bfrom\b")
_WORD_BYTES = frozenset(b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
#: Calls whose literal first argument names a module imported at run time.
_IMPORT_CALLS = ("import_module", "__import__")
_LITERAL_CALL = re.compile(rb"\b(?:import_module|__import__)\(\s*[rRuU]?[\"']")
#: The fields of a node that hold nested statements (``handlers``: ``except`` clauses, ``cases``: ``match`` cases).
_BODIES = ("body", "orelse", "finalbody", "handlers", "cases")

#: One import: (level, module, names).
#: ``import a.b`` is (0, "a.b", ()); ``from ..x import y, z`` is (2, "x", ("y", "z")).
Import = tuple[int, str, tuple[str, ...]]


def _literal_call(source: bytes) -> bool:
    """The source may call ``import_module`` / ``__import__`` with a literal module name."""
    return any(call.encode() + b"(" in source for call in _IMPORT_CALLS) and _LITERAL_CALL.search(source) is not None


def _records(nodes: Sequence[ast.AST]) -> list[Import]:
    out: list[Import] = []
    for node in nodes:
        if isinstance(node, ast.Import):
            out.extend((0, alias.name, ()) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module or "", tuple(a.name for a in node.names if a.name != "*")))
        elif isinstance(node, ast.Call) and node.args:
            func, arg = node.func, node.args[0]
            called = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if called in _IMPORT_CALLS and isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                out.append((0, arg.value, ()))
    return out


def _statements(tree: ast.Module) -> list[ast.stmt]:
    """Every statement of a module, nested ones too.

    Function, class, ``if``, ``try``, ``with``, loop and ``match`` bodies included.
    """
    out: list[ast.stmt] = []
    todo: list[ast.AST] = [tree]
    while todo:
        node = todo.pop()
        for field in _BODIES:
            children = getattr(node, field, None)
            if isinstance(children, list):
                todo.extend(children)
                out.extend(c for c in children if isinstance(c, ast.stmt))
    return out


def scan_full(source: bytes, filename: str = "<source>") -> list[Import]:
    """Every import of a module's source, from its syntax tree: each import statement, wherever it stands, and
    each ``import_module("...")`` / ``__import__("...")`` call with a literal name.

    Raises
    ------
    SyntaxError
        The source does not parse (naming ``filename``).
    """
    tree = ast.parse(source, filename=filename)
    nodes: Sequence[ast.AST] = list(ast.walk(tree)) if _literal_call(source) else _statements(tree)
    return _records(nodes)


def _statement_end(source: bytes, begin: int) -> int:
    """Where the logical line starting at ``begin`` ends.

    That is: its brackets closed, its last line not ending in a backslash.
    """
    end = begin
    while True:
        end = source.find(b"\n", end)
        if end < 0:
            return len(source)
        text = source[begin:end]
        if text.count(b"(") <= text.count(b")") and not text.rstrip(b"\r").endswith(b"\\"):
            return end
        end += 1


def scan_fast(source: bytes) -> list[Import] | None:
    """The imports of a module's source from its import statements alone, or None.

    Parses only the import statements, not the whole file as :func:`scan_full`
    does. Finds each word ``import``: one that is a line's first word, or
    follows ``from <module>`` at the start of its line, begins a statement,
    which is parsed with its bracketed or backslash continuation lines. Any other is
    prose (a docstring's or a comment's "slow to import"), unless it could be
    a statement's keyword after all: after a ``:`` or ``;`` (``if x: import
    y``), after the word ``from`` elsewhere on its line, or at the start of a
    backslash continuation line; then, as when a statement does not parse or
    the source calls ``importlib.import_module`` / ``__import__``, the answer
    is None and the caller falls back to :func:`scan_full`. A docstring line
    that reads like an import statement counts as one (conservative: it can
    only add a file).
    """
    if _literal_call(source):
        return None
    pieces: list[bytes] = []
    done = 0  # the end of the last statement found
    at = source.find(b"import")
    while at >= 0:
        after = at + len(b"import")
        is_word = ((at == 0 or source[at - 1] not in _WORD_BYTES)
                   and (after == len(source) or source[after] not in _WORD_BYTES))
        if is_word and at >= done:
            line = source.rfind(b"\n", 0, at) + 1
            before = source[line:at].strip()
            last = line - 2  # the last character of the line before
            last -= last >= 0 and source[last] == 0x0D  # the carriage return of a CRLF
            if last >= 0 and source[last] == 0x5C:
                return None  # a backslash continuation line: its statement starts on a line before
            if not before or _FROM_MODULE.fullmatch(before):
                done = _statement_end(source, line)
                pieces.append(source[line:done].strip())
            elif before.endswith((b":", b";")) or _FROM_WORD.search(before):
                return None
        at = source.find(b"import", after)
    try:
        body = ast.parse(b"\n".join(pieces)).body
    except SyntaxError:
        return None
    if not all(isinstance(node, (ast.Import, ast.ImportFrom)) for node in body):
        return None
    return _records(body)


@lru_cache(maxsize=4096)
def _scan(source: bytes, filename: str) -> tuple[Import, ...]:
    """The imports of a source (cached per process by content: stages share most of their files)."""
    fast = scan_fast(source)
    return tuple(fast if fast is not None else scan_full(source, filename))


def imported_modules(source: bytes, name: str, is_package: bool, top: str, filename: str = "<source>") -> set[str]:
    """Every module name under ``top`` that the source of module ``name`` may import, absolute.

    Each ``from X import y`` gives ``X`` and ``X.y`` (the caller keeps
    ``X.y`` only if it is a module). Relative imports are resolved against the
    module's package (``name`` itself when ``is_package``: an ``__init__.py``);
    one that climbs above ``top`` is left out (it could not be imported either).

    Raises
    ------
    SyntaxError
        An import statement of the source does not parse (naming ``filename``). Other code is
        not checked: a file is hashed as it is, and importing it fails at run time.
    """
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for level, module, names in _scan(source, filename):
        if level:
            parts = package.split(".")
            if level - 1 >= len(parts):
                continue
            base = ".".join(parts[: len(parts) - (level - 1)])
            base = f"{base}.{module}" if module else base
        else:
            base = module
        found.add(base)
        found.update(f"{base}.{n}" for n in names)
    return {n for n in found if n == top or n.startswith(top + ".")}


def _with_parents(name: str) -> list[str]:
    """``a.b.c`` -> ``a``, ``a.b``, ``a.b.c``: importing a module imports every package on its path."""
    parts = name.split(".")
    return [".".join(parts[: i + 1]) for i in range(len(parts))]


def closure(package: Path, roots: list[str], index: dict[str, str] | None = None) -> dict[str, bytes]:
    """The files ``roots`` and every package file they import, transitively (with the packages' ``__init__.py``).

    Parameters
    ----------
    package : Path
        The top package's folder (``.../pipeline``); module names resolve against its files, never ``sys.path``.
    roots : list of str
        ``.py`` files, posix paths relative to ``package``.
    index : dict of str to str, optional
        :func:`module_files` of ``package``, if the caller has it already.

    Returns
    -------
    dict of str to bytes
        Each file's contents by its posix path relative to ``package``, in sorted order of the paths.

    Raises
    ------
    SyntaxError
        An import statement of a file of the closure does not parse (naming the file).
    FileNotFoundError
        A root is not a module of the package.
    """
    package = package.resolve()
    index = module_files(package) if index is None else index
    names = {rel: name for name, rel in index.items()}
    unknown = [r for r in roots if r not in names]
    if unknown:
        raise FileNotFoundError(f"{package / unknown[0]}: not a module of the package {package}")
    sources: dict[str, bytes] = {}
    todo = [names[r] for r in roots]
    while todo:
        name = todo.pop()
        rel = index[name]
        if rel in sources:
            continue
        path = package / rel
        sources[rel] = source = path.read_bytes()
        imported = imported_modules(source, name, rel.endswith("__init__.py"), package.name, str(path))
        for module in {name, *imported}:
            # ``X.y`` of ``from X import y`` is no module when y is a name defined in X: then not in the index.
            todo.extend(m for m in _with_parents(module) if m in index and index[m] not in sources)
    return {rel: sources[rel] for rel in sorted(sources)}


def stage_files(package: Path, stage: str) -> list[str]:
    """The files stage ``stage``'s code version hashes: posix paths relative to ``package``, sorted.

    The stage package's own ``.py`` files (``stages/<stage>/**``) and their :func:`closure`.

    Raises
    ------
    FileNotFoundError
        ``package/stages/<stage>/`` is not a package folder.
    SyntaxError
        An import statement does not parse (naming the file).
    """
    return list(_stage_sources(package, stage))


def _stage_sources(package: Path, stage: str) -> dict[str, bytes]:
    package = package.resolve()
    folder = package / "stages" / stage
    if not (folder / "__init__.py").is_file():
        raise FileNotFoundError(f"{folder}: no stage package {stage!r} (no __init__.py)")
    own, index = f"stages/{stage}/", module_files(package)
    return closure(package, [rel for rel in index.values() if rel.startswith(own)], index)


def stage_code_version(package: Path, stage: str) -> str:
    """Hash (16 hex digits) of the files of :func:`stage_files`: each one's relative path and bytes, in path order.

    Parameters
    ----------
    package : Path
        The top package's folder (``.../pipeline``).
    stage : str
        A stage package's name (``pipeline/stages/<stage>/``).
    """
    digest = hashlib.sha256()
    for rel, data in _stage_sources(package, stage).items():
        digest.update(f"{rel}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()[:16]


#: The third-party distributions whose code computes or writes the stages' outputs (their versions are in every key).
LIBRARIES = ("numpy", "scipy", "numba", "pandas", "pyarrow", "scikit-fda", "scikit-learn", "movement-primitives",
             "dtaidistance", "ezc3d", "rerun-sdk")


@lru_cache(maxsize=1)
def library_versions() -> dict[str, str]:
    """The installed version of each of :data:`LIBRARIES`, read once per process.

    ``"absent"`` for one not installed.
    """
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions
