"""References to documentation stay inside the repository and point at files and sections that exist.

A clone of the repository alone must carry its design docs: every ``docs/…`` path named in the source,
configs, scripts, tests, README.md and docs/ itself exists, every cited DATA_SPEC.md section and DESIGN.md
heading exists, every relative link of README.md and docs/**/*.md reaches an existing file and heading, and
nothing points at a ``shared`` folder outside the repository.

README.md is the front door: at most 200 lines, first the two commands of ``./dev`` (demo, tests), the test
command exactly as ``.ci/run`` runs it, one row of
its command table for every ``egoflow`` command, and, like every page of docs/ and every config, no words
from the project's history (issue numbers, work sessions, stops, lent machines); the Python sources carry no
issue numbers or stops either. Every file under docs/ is reached by links from README.md, so none is an orphan.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCANNED = ("README.md", "pyproject.toml", "setup.py", ".ci", "cli", "configs", "data_prep", "docs", "egoflow", "scripts",
           "tests")
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".sh", ".txt", ""}
SKIPPED_DIRS = {"__pycache__", "golden"}  # golden data, not references (its README is checked by name below)
THIS = Path(__file__).resolve()

DOC_PATH = re.compile(r"(?<![\w/.-])docs/[\w./*-]*\w")  # "*" for a glob such as docs/evidence/iters_*.png
OUTSIDE = re.compile(r"\.\./shared|/work/shared|shared/(?:docs|golden)")
BARE_DOC = re.compile(r"(?<![\w/.])(?:DESIGN|DATA_SPEC|LATTICE_NOTES)\b")
SPEC_SECTION = re.compile(r"DATA_SPEC\.md (§[A-D]\d*(?:[.,–-]\s*§?[A-D]?\d+)*(?:,\s*§[A-D]\d*)*)")
DESIGN_SECTION = re.compile(r'DESIGN\.md ("[^"]+"(?:,\s*"[^"]+")*)')
MD_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
MD_TARGET = re.compile(r"\]\(([^)\s]*)\)")  # the whole target, "path#anchor", "#anchor" or "path"
FENCE = re.compile(r"^(```|~~~)")
INLINE_CODE = re.compile(r"`[^`\n]*`")
HISTORY = re.compile(r"(?P<who>\S+\s+)?\bissues?\s+#?\d+|\b(?:this|that|previous|next|last|the) stop\b"
                     r"|\blent\b|\bsessions?\b", re.IGNORECASE)
# In code "lent" and "session" are ordinary words (a buffer lent out, pytest's session scope): only issue
# numbers and stops are history there.
UPSTREAM = re.compile(r"[\w.-]+/[\w.-]*\w")  # "ucbdrive/hd3", not "docs/page.md,"
CODE_HISTORY = re.compile(r"(?P<who>\S+\s+)?\bissues?\s+#?\d+|\b(?:this|that|previous|next|last|the) stop\b",
                          re.IGNORECASE)
GOLDEN_README = "tests/golden/README.md"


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


MARKDOWN_DOCS = sorted({p.relative_to(REPO).as_posix() for p in FILES if p.suffix == ".md"
                         and p.relative_to(REPO).parts[0] in ("docs", "README.md")} | {GOLDEN_README})


def _prose(path: Path) -> list[str]:
    """The page's lines outside fenced code blocks, with inline code removed."""
    lines, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
        elif not fenced:
            lines.append(INLINE_CODE.sub("", line))
    return lines


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    anchors, seen, fenced = set(), {}, False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
        elif not fenced and re.match(r"#{1,6}\s", line):
            slug = _slug(line.lstrip("#").strip().rstrip("#"))
            anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
            seen[slug] = seen.get(slug, 0) + 1
    return anchors


def _targets(path: Path) -> list[str]:
    return [t for line in _prose(path) for t in MD_TARGET.findall(line)
            if t and "://" not in t and not t.startswith("mailto:")]


def test_the_link_check_sees_every_page():
    assert {"README.md", "docs/DESIGN.md", "docs/guide/data.md", "docs/performance.md",
            "docs/evidence/flyingthings_table4.md", GOLDEN_README} <= set(MARKDOWN_DOCS)


@pytest.mark.parametrize("doc", MARKDOWN_DOCS)
def test_relative_markdown_links_resolve(doc):
    path = REPO / doc
    targets = [t for t in MD_LINK.findall(path.read_text(encoding="utf-8")) if "://" not in t]
    broken = [t for t in targets if not (path.parent / t).exists()]
    assert not broken, f"{doc}: links to missing files: {broken}"


@pytest.mark.parametrize("doc", MARKDOWN_DOCS)
def test_markdown_anchors_resolve(doc):
    """A link "page.md#heading" or "#heading" names a heading of that page (GitHub's anchors)."""
    path = REPO / doc
    broken = []
    for target in _targets(path):
        file, _, anchor = target.partition("#")
        page = (path.parent / file) if file else path
        if anchor and page.suffix == ".md" and page.is_file() and anchor not in _anchors(page):
            broken.append(target)
    assert not broken, f"{doc}: links to headings that do not exist: {broken}"


def test_readme_is_a_front_door():
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines: move detail into docs/ (at most 200)"


def test_readme_shows_the_ci_test_command():
    """.ci/run runs "the test command, exactly as README.md shows it": the README has it as a line of its own."""
    run = (REPO / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(run) if "exactly as README.md shows it" in line)
    command = next(line.strip() for line in run[marker + 1:] if line.strip())
    fenced, shown = False, []
    for line in (REPO / "README.md").read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
        elif fenced:
            shown.append(line.strip())
    assert command in shown, f"README.md does not show .ci/run's test command {command!r} on a line of its own"


def test_readme_starts_with_two_commands_that_install_demo_and_test():
    """The first code block takes a machine with only Python to the demo's table and a passing suite: two
    commands of ./dev, which installs what they need; the second is .ci/run's own test command."""
    lines, fenced, blocks = (REPO / "README.md").read_text(encoding="utf-8").splitlines(), False, [[]]
    for line in lines:
        if FENCE.match(line.strip()):
            fenced = not fenced
            if not fenced:
                blocks.append([])
        elif fenced:
            blocks[-1].append(line.split("#")[0].strip())
    first = [command for command in blocks[0] if command]
    run = (REPO / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(run) if "exactly as README.md shows it" in line)
    assert first == ["./dev demo", next(line.strip() for line in run[marker + 1:] if line.strip())]
    dev = (REPO / "dev").read_text()
    assert (REPO / "dev").stat().st_mode & 0o111, "./dev is not executable"
    for step in ("python3 -m venv", "pip install -q torch==2.13.0", "-c constraints.txt -e \".[test]\"",
                 "demo) shift; exec egoflow demo", "test) shift; exec pytest -q"):
        assert step in dev, f"./dev lacks {step!r}"


def _commands(group, prefix=()) -> list[str]:
    names = []
    for name, command in sorted(group.commands.items()):
        if getattr(command, "hidden", False):
            continue
        if hasattr(command, "commands"):
            names += _commands(command, prefix + (name,))
        else:
            names.append(" ".join(prefix + (name,)))
    return names


def test_readme_command_table_has_every_command():
    typer = pytest.importorskip("typer")
    from egoflow.cli.app import app

    names = _commands(typer.main.get_command(app))
    assert {"fit", "prep check"} <= set(names)
    rows = [line for line in (REPO / "README.md").read_text(encoding="utf-8").splitlines() if line.startswith("| `egoflow ")]
    missing = [name for name in names if not any(row.startswith(f"| `egoflow {name}") and
                                                 row[len(f"| `egoflow {name}"):][:1] in (" ", "`")
                                                 for row in rows)]
    assert not missing, f"README.md's command table lacks a row for: {missing}"


def _upstream(match: re.Match) -> bool:
    """An issue of another repository, cited by its "owner/name" right before it."""
    return bool(match.group("who") and UPSTREAM.fullmatch(match.group("who").strip()))


def test_no_words_from_the_project_history():
    """Pages state what the project is; an upstream citation such as "ucbdrive/hd3 issue #27" is allowed."""
    pages = [REPO / d for d in MARKDOWN_DOCS] + sorted((REPO / "configs").rglob("*.yaml"))
    found = [f"{_where(path, n)}: {m.group(0).strip()}"
             for path in pages
             for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
             for m in HISTORY.finditer(line) if not _upstream(m)]
    assert not found, "words from the project's history (state the facts instead):\n" + "\n".join(found)


def test_no_issue_numbers_in_the_code():
    """Comments, docstrings and strings say why, not which issue asked for it."""
    sources = [p for p in FILES if p.suffix == ".py"]
    assert REPO / "egoflow" / "bench" / "train.py" in sources
    found = [f"{_where(path, n)}: {m.group(0).strip()}"
             for path in sources
             for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
             for m in CODE_HISTORY.finditer(line) if not _upstream(m)]
    assert not found, "words from the project's history in the code (state the facts instead):\n" + "\n".join(found)


def _linked_files(page: Path) -> set[Path]:
    """The files a page's links (images included) point at, outside code, itself left out."""
    linked = set()
    for target in _targets(page):
        file = target.partition("#")[0]
        if file:
            path = (page.parent / file).resolve()
            if path.is_file() and path != page.resolve():
                linked.add(path)
    return linked


def test_every_file_under_docs_is_reached_from_the_readme():
    """No orphans: following links from README.md through the pages reaches every file under docs/."""
    reached, todo = set(), [(REPO / "README.md").resolve()]
    while todo:
        page = todo.pop()
        for path in _linked_files(page) - reached:
            reached.add(path)
            if path.suffix == ".md":
                todo.append(path)
    files = [p.resolve() for p in (REPO / "docs").rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    assert (REPO / "docs" / "results.md").resolve() in files
    orphans = sorted(p.relative_to(REPO).as_posix() for p in files if p not in reached)
    assert not orphans, "files under docs/ that no link from README.md reaches:\n" + "\n".join(orphans)
