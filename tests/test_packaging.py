"""Packaging: constraints.txt pins every dependency of pyproject.toml (runtime and test) to one exact version,
and the tests run under plain ``pytest`` as well as ``python -m pytest``."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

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
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11, what CI runs
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        requirements += extra
    pins = _pins()
    unpinned = sorted({_requirement_name(r) for r in requirements} - set(pins))
    assert not unpinned, f"constraints.txt lacks pins for {unpinned}: regenerate it from pip freeze"


def test_torch_pin_matches_what_ci_installs_first():
    """.ci/run installs through ./dev (as the README's first commands do): torch first, then the pins."""
    assert re.search(r"^\./dev ", (REPO / ".ci" / "run").read_text(), re.MULTILINE)
    dev = (REPO / "dev").read_text()
    installed = re.search(r"pip install -q torch==(\S+)", dev).group(1)
    assert _pins()["torch"] == installed
    assert dev.index("torch==") < dev.index("-c constraints.txt")


def test_no_test_module_imports_another():
    """Plain ``pytest`` puts tests/ itself, not the repository root, on sys.path, so ``from tests.x import``
    only works under ``python -m pytest``; shared helpers are fixtures of tests/conftest.py instead."""
    pattern = re.compile(r"^\s*(?:from\s+tests(?:\.|\s)|import\s+tests\b)|^\s*from\s+(?:conftest|test_\w+)\s+import",
                         re.MULTILINE)
    offenders = [f"{path.relative_to(REPO)}: {match.group(0).strip()}"
                 for path in sorted((REPO / "tests").glob("*.py")) for match in pattern.finditer(path.read_text())]
    assert not offenders, "test modules importing other test modules:\n" + "\n".join(offenders)


@pytest.mark.slow
def test_the_wheel_installs_the_presets_and_recipes_and_leaves_the_studies_in_the_source_tree(tmp_path):
    """Built from a copy of the tree (a build writes build/ and *.egg-info beside setup.py)."""
    pytest.importorskip("setuptools", minversion="77")  # pyproject.toml's build requirement
    import subprocess
    import sys
    import zipfile

    source = tmp_path / "src"
    for name in ("setup.py", "pyproject.toml", "README.md"):
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        (source / name).write_bytes((REPO / name).read_bytes())
    for folder in ("cli", "configs", "data_prep", "egoflow"):
        shutil.copytree(REPO / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path / "wheel")], check=True, capture_output=True)
    wheel, = (tmp_path / "wheel").glob("egoflow-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    # One top-level package: no other distribution's cli or data_prep collides with the CLI's or prep's modules.
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {"egoflow"}
    assert {"egoflow/cli/app.py", "egoflow/cli/commands/fit.py", "egoflow/data_prep/store/reader.py",
            "egoflow/base/presets.py"} <= set(names)
    entry_points, = (n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "egoflow = egoflow.cli.app:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
    shipped = sorted(n.removeprefix("egoflow/configs/") for n in names if n.startswith("egoflow/configs/"))
    presets = sorted(str(p.relative_to(REPO / "configs")) for p in (REPO / "configs").rglob("*.yaml")
                     if p.relative_to(REPO / "configs").parts[0] != "studies")
    assert shipped == presets
    assert "aliases.yaml" in shipped and {"model/tiny.yaml", "recipes/cpu-hybrid-k5-moments-pose16-ft8192.yaml"} <= set(shipped)
