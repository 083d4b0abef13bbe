"""Griffe extension for the API reference: the docstrings' reStructuredText bits as Markdown.

The package's docstrings are numpy style with a few reStructuredText habits
that Markdown does not know. Before mkdocstrings renders them, this rewrites,
in the rendered text only (the sources are untouched):

* Sphinx roles (``:func:`~pipeline.core.arm.chain.forward_kinematics```,
  ``:mod:`...```, ``:class:``, ...) into optional cross-references: a link
  where the target is rendered in the reference, plain code where it is not;
* ``.. math::`` blocks into display maths (``$$ ... $$``, arithmatex);
* simple tables (``===== =====`` borders) into Markdown tables;
* a literal block's ``text::`` into ``text:`` (the indented block after it is
  already a Markdown code block).

Loaded by ``mkdocs.yml`` (``extensions: [docs/griffe_rst.py]``).
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|data|attr|exc|obj|const):`(?P<body>[^`]+)`")
MATH = re.compile(r"^(?P<indent>\s*)\.\. math::\s*$")
BORDER = re.compile(r"^\s*=+(?: +=+)+\s*$")


class RstToMarkdown(griffe.Extension):
    """Rewrite every docstring of the package once it is loaded (:meth:`on_package`)."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = markdown(obj.docstring.value, obj, loader)


def _objects(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)  # type: ignore[arg-type]


def markdown(text: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str:
    """One docstring's text with its reStructuredText constructs as Markdown."""
    text = _math_blocks(text)
    text = _tables(text)
    text = re.sub(r"(\S)::$", r"\1:", text, flags=re.MULTILINE)
    return ROLE.sub(lambda m: _reference(m["body"], obj, loader), text)


def _reference(body: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str:
    body = body.strip()
    short = body.startswith("~")
    target = body.lstrip("~.")
    title = target.rsplit(".", 1)[-1] if short else target
    identifier = _resolve(target, obj, loader) or target
    return f'<autoref identifier="{html.escape(identifier)}" optional><code>{html.escape(title)}</code></autoref>'


def _resolve(target: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str | None:
    """The full path of ``target`` as written in ``obj``'s docstring: absolute, or relative to a scope around it."""
    scopes = [""]
    scope: griffe.Object | None = obj
    while scope is not None:
        scopes.append(scope.path + ".")
        scope = scope.parent
    for prefix in scopes:
        try:
            found = loader.modules_collection[prefix + target]
        except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            continue
        try:
            return found.final_target.path if found.is_alias else found.path
        except (griffe.AliasResolutionError, griffe.CyclicAliasError):
            return found.path
    return None


def _math_blocks(text: str) -> str:
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        match = MATH.match(lines[i])
        if not match:
            out.append(lines[i])
            i += 1
            continue
        indent = match["indent"]
        i += 1
        body: list[str] = []
        while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            body.append(lines[i])
            i += 1
        while body and not body[-1].strip():
            body.pop()
        while body and not body[0].strip():
            body.pop(0)
        cut = min(len(b) - len(b.lstrip()) for b in body if b.strip()) if body else 0
        # At the margin: arithmatex finds no display maths in an indented (list item) block.
        out += ["", "$$", *(b[cut:] for b in body if b.strip()), "$$", ""]
    return "\n".join(out)


def _tables(text: str) -> str:
    """reStructuredText simple tables (top border, header, border, rows, bottom border) as Markdown tables."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        if not BORDER.match(lines[i]):
            out.append(lines[i])
            i += 1
            continue
        border = lines[i]
        spans = [(m.start(), m.end()) for m in re.finditer(r"=+", border)]
        end = next((j for j in range(i + 1, len(lines)) if BORDER.match(lines[j]) and j > i + 1), None)
        last = next((j for j in range(end + 1, len(lines)) if BORDER.match(lines[j])), None) if end else None
        if end is None or last is None:
            out.append(lines[i])
            i += 1
            continue
        header = _rows(lines[i + 1:end], spans)
        body = _rows(lines[end + 1:last], spans)
        indent = border[: len(border) - len(border.lstrip())]
        out.append("")
        for row in header[:1]:
            out.append(indent + "| " + " | ".join(row) + " |")
        out.append(indent + "|" + "|".join("---" for _ in spans) + "|")
        for row in body:
            out.append(indent + "| " + " | ".join(row) + " |")
        out.append("")
        i = last + 1
    return "\n".join(out)


def _rows(lines: list[str], spans: list[tuple[int, int]]) -> list[list[str]]:
    rows: list[list[str]] = []
    for line in lines:
        if not line.strip():
            continue
        cells = []
        for k in range(len(spans)):
            start = spans[k][0] if k else 0
            stop = spans[k + 1][0] if k + 1 < len(spans) else len(line)
            cells.append(line[start:stop].strip())
        if rows and not cells[0]:  # a continuation line: its text goes on in the row above
            rows[-1] = [f"{old} {new}".strip() for old, new in zip(rows[-1], cells, strict=True)]
        else:
            rows.append(cells)
    return [[c.replace("|", "\\|") for c in row] for row in rows]
