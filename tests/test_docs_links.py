"""Every relative link of the README, the docs pages and the benchmarks' README resolves.

``mkdocs build --strict`` (``make docs``) checks the links between the pages
of ``docs/``; the README and ``benchmarks/README.md`` are not pages of the
site, and the README links into the repository (``conf/``, ``docs/``, ...).
This checks all three kinds of file the same way: a relative link's file or
folder exists, and a ``#anchor`` names a heading of the Markdown file it
points at (the slug MkDocs gives it; GitHub's agrees for these headings).
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FILES = sorted([REPO / "README.md", REPO / "benchmarks" / "README.md", *(REPO / "docs").rglob("*.md")])

LINK = re.compile(r"(?<!!)\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"`[^`]*`")


def _outside_fences(text: str) -> list[str]:
    """The lines of a Markdown text, those of fenced code blocks blanked."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            line = ""
        lines.append("" if fenced else line)
    return lines


def slug(heading: str) -> str:
    """The anchor of a heading, as MkDocs (Python-Markdown's toc) makes it."""
    text = re.sub(r"`|\*\*|\*|\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(path: Path) -> set[str]:
    """The heading anchors of a Markdown file (explicit ``{#id}`` attributes included)."""
    found = set()
    for line in _outside_fences(path.read_text()):
        match = re.match(r"^#{1,6}\s+(?P<title>.*?)\s*(\{#(?P<id>[\w-]+)\})?\s*$", line)
        if match:
            found.add(match["id"] or slug(match["title"]))
    return found


def links(path: Path) -> list[tuple[int, str]]:
    """``(line number, target)`` of every Markdown link outside code (images left out)."""
    lines = _outside_fences(path.read_text())
    return [(n, m["target"]) for n, line in enumerate(lines, 1) for m in LINK.finditer(CODE_SPAN.sub("", line))]


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(path: Path) -> None:
    broken = []
    for line, target in links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(f"line {line}: {target} (no {dest.relative_to(REPO) if REPO in dest.parents else dest})")
        elif anchor and dest.is_file() and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"line {line}: {target} (no heading #{anchor} in {dest.relative_to(REPO)})")
    assert not broken, f"{path.relative_to(REPO)}: broken links:\n" + "\n".join(broken)


def test_files_are_found() -> None:
    assert REPO / "README.md" in FILES and any(p.parent.name == "method" for p in FILES)


def test_checker_catches_a_broken_link(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other page\n\n## A section\n")
    page.write_text("[ok](other.md#a-section) [bad anchor](other.md#nope) [missing](gone.md) `[code](x.md)`\n")
    found = links(page)
    assert [t for _, t in found] == ["other.md#a-section", "other.md#nope", "gone.md"]
    assert "a-section" in anchors(tmp_path / "other.md")
    assert slug("Check against the database's own joint angles") == "check-against-the-databases-own-joint-angles"
