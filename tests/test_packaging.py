"""constraints.txt pins every dependency of pyproject.toml (runtime and test) to one exact version."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11, what CI runs

REPO = Path(__file__).resolve().parents[1]


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(requirement: str) -> str:
    return _normalise(re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement).group(1))


def _pins() -> dict[str, str]:
    pins = {}
    for number, line in enumerate((REPO / "constraints.txt").read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if line:
            match = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)", line)
            assert match, f"constraints.txt:{number}: {line!r} is not an exact pin NAME==VERSION"
            pins[_normalise(match.group(1))] = match.group(2)
    return pins


def test_every_dependency_has_an_exact_pin():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        requirements += extra
    pins = _pins()
    unpinned = sorted({_requirement_name(r) for r in requirements} - set(pins))
    assert not unpinned, f"constraints.txt lacks pins for {unpinned}: regenerate it from pip freeze"


def test_torch_pin_matches_what_ci_installs_first():
    run = (REPO / ".ci" / "run").read_text()
    installed = re.search(r"pip install -q torch==(\S+)", run).group(1)
    assert _pins()["torch"] == installed
    assert "-c constraints.txt" in run
