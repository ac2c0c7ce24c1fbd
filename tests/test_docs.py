"""References to documentation stay inside the repository and point at files and sections that exist.

A clone of the repository alone must carry its design docs: every ``docs/…`` path named in the source,
configs, scripts, tests, README.md and docs/ itself exists, every cited DATA_SPEC.md section and DESIGN.md
heading exists, and nothing points at the sibling ``shared`` folder the docs once lived in.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCANNED = ("README.md", "pyproject.toml", ".ci", "cli", "configs", "data_prep", "docs", "egoflow", "scripts", "tests")
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".sh", ".txt", ""}
SKIPPED_DIRS = {"__pycache__", "golden", "evidence"}  # data and measured results, not references
THIS = Path(__file__).resolve()

DOC_PATH = re.compile(r"(?<![\w/.-])docs/[\w./*-]*\w")  # "*" for a glob such as docs/evidence/iters_*.png
OUTSIDE = re.compile(r"\.\./shared|/work/shared|shared/(?:docs|golden)")
BARE_DOC = re.compile(r"(?<![\w/.])(?:DESIGN|DATA_SPEC|LATTICE_NOTES)\b")
SPEC_SECTION = re.compile(r"DATA_SPEC\.md (§[A-D]\d*(?:[.,–-]\s*§?[A-D]?\d+)*(?:,\s*§[A-D]\d*)*)")
DESIGN_SECTION = re.compile(r'DESIGN\.md ("[^"]+"(?:,\s*"[^"]+")*)')
MD_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _files() -> list[Path]:
    out = []
    for top in SCANNED:
        root = REPO / top
        candidates = [root] if root.is_file() else root.rglob("*") if root.is_dir() else []
        for path in candidates:
            if (path.is_file() and path.suffix in SUFFIXES and path.resolve() != THIS
                    and not SKIPPED_DIRS.intersection(path.relative_to(REPO).parts)):
                out.append(path)
    return sorted(out)


FILES = _files()


def _lines():
    for path in FILES:
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            yield path, number, line


def _where(path: Path, number: int) -> str:
    return f"{path.relative_to(REPO)}:{number}"


def _headings(path: Path) -> list[str]:
    return [line.lstrip("#").strip() for line in path.read_text(encoding="utf-8").splitlines()
            if line.startswith("#")]


def test_the_scan_sees_the_tree():
    names = {p.relative_to(REPO).as_posix() for p in FILES}
    assert {"README.md", "docs/DESIGN.md", "docs/DATA_SPEC.md", "docs/LATTICE_NOTES.md",
            "data_prep/store/schema.py"} <= names


def test_every_docs_path_exists():
    missing = [f"{_where(p, n)}: {m}" for p, n, line in _lines() for m in DOC_PATH.findall(line)
               if not any(REPO.glob(m))]
    assert not missing, "references to docs/ files that do not exist:\n" + "\n".join(missing)


def test_nothing_points_outside_the_repository():
    outside = [f"{_where(p, n)}: {line.strip()}" for p, n, line in _lines() if OUTSIDE.search(line)]
    assert not outside, "references outside the repository:\n" + "\n".join(outside)


def test_design_docs_are_named_by_their_path_inside_docs():
    """Outside docs/ a bare "DESIGN.md" cannot be found from a clone; inside docs/ the siblings are linked."""
    bare = [f"{_where(p, n)}: {line.strip()}" for p, n, line in _lines()
            if p.parent != REPO / "docs" and BARE_DOC.search(line.replace("docs/", "docs_"))]
    assert not bare, "name the docs as docs/DESIGN.md, docs/DATA_SPEC.md, docs/LATTICE_NOTES.md:\n" + "\n".join(bare)


def test_cited_data_spec_sections_exist():
    sections = {h.split(".")[0].split()[0] for h in _headings(REPO / "docs" / "DATA_SPEC.md")}
    sections |= {s[0] for s in sections}  # "§C" cites the whole part C
    cited = [(p, n, ref) for p, n, line in _lines() for group in SPEC_SECTION.findall(line)
             for ref in re.findall(r"[A-D]\d*", group)]
    assert cited, "no DATA_SPEC.md section citations found: the pattern is stale"
    unknown = [f"{_where(p, n)}: §{ref}" for p, n, ref in cited if ref not in sections]
    assert not unknown, "DATA_SPEC.md sections that do not exist:\n" + "\n".join(unknown)


def test_cited_design_headings_exist():
    headings = _headings(REPO / "docs" / "DESIGN.md")
    cited = [(p, n, name) for p, n, line in _lines() for group in DESIGN_SECTION.findall(line)
             for name in re.findall(r'"([^"]+)"', group)]
    assert cited, "no DESIGN.md heading citations found: the pattern is stale"
    unknown = [f'{_where(p, n)}: "{name}"' for p, n, name in cited
               if not any(h.startswith(name) for h in headings)]
    assert not unknown, "DESIGN.md headings that do not exist:\n" + "\n".join(unknown)


@pytest.mark.parametrize("doc", sorted(p.relative_to(REPO).as_posix() for p in FILES if p.suffix == ".md"
                                       and p.relative_to(REPO).parts[0] in ("docs", "README.md")))
def test_relative_markdown_links_resolve(doc):
    path = REPO / doc
    targets = [t for t in MD_LINK.findall(path.read_text(encoding="utf-8")) if "://" not in t]
    broken = [t for t in targets if not (path.parent / t).exists()]
    assert not broken, f"{doc}: links to missing files: {broken}"
