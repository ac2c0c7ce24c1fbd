"""The package import graph: no two modules import each other, however indirectly, imports run one way between
packages, and egoflow.data_prep needs nothing of egoflow but egoflow.base.

Read from the source with ``ast``, nothing imported: every ``import`` and ``from ... import`` of egoflow/ and of the
folders installed as egoflow.cli (cli/) and egoflow.data_prep (data_prep/) counts, at the top of a module or inside
a function, and under ``if TYPE_CHECKING`` too (a circle a type checker must untangle is still a circle).
``from package import name`` is an edge to the submodule ``package.name`` where one exists, else to the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {"egoflow": "egoflow", "cli": "egoflow.cli", "data_prep": "egoflow.data_prep"}  # folder -> installed name
RETIRED = {"cli", "data_prep", "egoflow_base"}  # top-level names the wheel does not install
MAX_IMPORTED_NAMES = 25
# Above the limit, at their counts: the command with the most options to pass on, the converter that wires the
# most of prep together.
IMPORT_HEAVY = {"egoflow.cli.commands.predict": 26, "egoflow.data_prep.kitti.convert": 27}


def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__)."""
    found = {}
    for folder, package in FOLDERS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = [package, *path.relative_to(REPO / folder).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return found


def _known(name: str, modules: dict) -> str | None:
    """``name`` or its nearest enclosing module that is one of ours (None: outside the packages)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _import_source(node: ast.ImportFrom, package: str) -> str | None:
    """The absolute module a ``from ... import`` reads from, relative imports resolved against ``package``."""
    if not node.level:
        return node.module
    base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of ours it imports."""
    modules = _modules()
    graph = {}
    for name, (path, is_package) in modules.items():
        package = name if is_package else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {_known(alias.name, modules) for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                source = _import_source(node, package)
                targets |= {_known(f"{source}.{alias.name}", modules) for alias in node.names}
        graph[name] = targets - {None, name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as one circle through them."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(_circle(graph, component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def _circle(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest path from the component's first module back to itself (breadth first), to print."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for v in frontier:
            for w in sorted(graph[v] & component):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    following.append(w)
        frontier = following
    return sorted(component)


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node


def imported_names(path: Path) -> set[str]:
    """The distinct names of ours a module imports: each ``from X import a`` (X ours or relative) and ``import X``."""
    names = set()
    for node in _imports(path):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").split(".")[0] == "egoflow"):
            names |= {f"{'.' * node.level}{node.module or ''}:{alias.name}" for alias in node.names}
        elif isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names if alias.name.split(".")[0] == "egoflow"}
    return names


def test_the_graph_is_read():
    graph = import_graph()
    assert "egoflow.base.errors" in graph["egoflow.data_prep.errors"]
    assert "egoflow.checkpoint_io" in graph["egoflow.training.run"]
    assert "egoflow.cli.common" in graph["egoflow.cli.commands.predict"]


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    found = cycles(import_graph())
    assert not found, "import circles:\n" + "\n".join(" -> ".join(circle) for circle in found)


def test_the_layers_import_one_way():
    """egoflow.base imports nothing of ours but itself, egoflow.data_prep only egoflow.base and itself (so prep needs no
    torch), and nothing outside egoflow.cli imports egoflow.cli."""
    packages = package_graph(import_graph())
    assert packages["egoflow.base"] == set(), packages["egoflow.base"]
    assert packages["egoflow.data_prep"] == {"egoflow.base"}, packages["egoflow.data_prep"]
    assert not sorted(package for package, targets in packages.items() if "egoflow.cli" in targets)
    assert {"egoflow.cli", "egoflow.layers", "egoflow.evaluation"} <= packages.keys()


def _retired_imports(path: Path) -> list[int]:
    lines = []
    for node in _imports(path):
        roots = ({alias.name.split(".")[0] for alias in node.names} if isinstance(node, ast.Import)
                 else set() if node.level else {(node.module or "").split(".")[0]})
        if roots & RETIRED:
            lines.append(node.lineno)
    return lines


def test_nothing_imports_the_retired_top_level_names():
    """The wheel installs egoflow alone; a leftover ``import cli`` would only work from a checkout's root."""
    files = [path for path, _ in _modules().values()] + sorted((REPO / "tests").glob("*.py")) \
        + sorted((REPO / "scripts").glob("*.py"))
    found = [f"{path.relative_to(REPO)}:{line}" for path in files for line in _retired_imports(path)]
    assert not found, "imports of cli, data_prep or egoflow_base:\n" + "\n".join(found)


def test_the_retired_name_check_sees_old_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import cli.app\nfrom data_prep.io import files\nfrom egoflow.base import errors\n"
                      "from . import cli\n\ndef f():\n    from egoflow_base.errors import ConfigError\n")
    assert _retired_imports(module) == [1, 2, 7]


def test_no_module_imports_more_than_the_limit():
    counts = {name: len(imported_names(path)) for name, (path, _) in _modules().items()}
    over = {name: n for name, n in counts.items() if n > max(MAX_IMPORTED_NAMES, IMPORT_HEAVY.get(name, 0))}
    assert not over, f"modules importing more than {MAX_IMPORTED_NAMES} names of ours: {over}"
    assert max(counts.values()) > 20  # the count sees the CLI's and the converters' imports


def test_the_name_count_counts_each_name_once(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\nimport egoflow.api\nfrom egoflow.base.errors import ConfigError, EgoflowError\n"
                      "from . import sibling\nfrom numpy import array\n\ndef f():\n"
                      "    from egoflow.base.errors import ConfigError\n")
    assert imported_names(module) == {"egoflow.api", "egoflow.base.errors:ConfigError",
                                      "egoflow.base.errors:EgoflowError", ".:sibling"}


# What a package's __init__.py may hold besides its docstring: only the top package's version and its
# lazily imported front door, `from egoflow import load_model` (docs/guide/evaluation.md).
INIT_EXTRAS = {"egoflow": {"__version__", "__all__", "__getattr__"}}


def _init_contents(path: Path) -> set[str]:
    """What an __init__.py defines or imports beyond its docstring and ``from __future__`` imports."""
    body = ast.parse(path.read_text(), str(path)).body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    names = set()
    for node in body:
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {alias.asname or alias.name for alias in node.names}
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
        else:
            names.add(ast.dump(node)[:60])
    return names


def test_package_inits_hold_only_their_docstring():
    """One convention: code lives in named modules and everyone imports a name from the module that
    defines it; an __init__.py documents its package and re-exports nothing."""
    offending = {}
    for name, (path, is_package) in _modules().items():
        if is_package:
            extra = _init_contents(path) - INIT_EXTRAS.get(name, set())
            if extra:
                offending[name] = sorted(extra)
    assert not offending, "__init__.py files that define or import names:\n" + "\n".join(
        f"{name}: {', '.join(names)}" for name, names in sorted(offending.items()))


def test_the_init_check_sees_a_reexport(tmp_path):
    init = tmp_path / "__init__.py"
    init.write_text('"""Docs."""\n\nfrom __future__ import annotations\n\nfrom pkg.mod import thing\nLIMIT = 3\n')
    assert _init_contents(init) == {"thing", "LIMIT"}
    init.write_text('"""Docs only."""\n')
    assert _init_contents(init) == set()


def package_graph(graph: dict[str, set[str]], depth: int = 2) -> dict[str, set[str]]:
    """The graph with each subpackage and each top-level module of a package taken as one node
    (``egoflow.evaluation.suite`` -> ``egoflow.evaluation``, ``egoflow.api`` stays itself); ``depth`` 3 joins
    one level further down (``egoflow.data_prep.store.schema`` -> ``egoflow.data_prep.store``)."""
    node = lambda module: ".".join(module.split(".")[:depth])  # noqa: E731
    packages: dict[str, set[str]] = {}
    for source, targets in graph.items():
        packages.setdefault(node(source), set()).update(node(t) for t in targets if node(t) != node(source))
    for targets in list(packages.values()):
        for target in targets:
            packages.setdefault(target, set())
    return packages


def test_the_package_graph_joins_a_package_s_modules():
    graph = {"egoflow.evaluation.suite": {"egoflow.evaluation.harness", "egoflow.metrics"},
             "egoflow.evaluation.harness": set(), "egoflow.metrics": set(), "egoflow.training.run": {"egoflow.metrics"}}
    assert package_graph(graph) == {"egoflow.evaluation": {"egoflow.metrics"}, "egoflow.metrics": set(),
                                    "egoflow.training": {"egoflow.metrics"}}
    assert cycles(package_graph({"p.a.x": {"p.b.y"}, "p.b.y": {"p.a.z"}, "p.a.z": set()})) == [["p.a", "p.b", "p.a"]]


def test_no_import_runs_back_up_between_egoflow_packages():
    packages = {name: targets for name, targets in package_graph(import_graph()).items()
                if name.split(".")[0] == "egoflow"}
    found = cycles({name: targets & packages.keys() for name, targets in packages.items()})
    assert not found, "packages importing each other:\n" + "\n".join(" -> ".join(circle) for circle in found)
    # evaluation stays below training: `test`, `predict` and `load_model` load a network without it
    assert "egoflow.training" in packages["egoflow.bench"] and "egoflow.evaluation" in packages["egoflow.training"]
    assert not {"egoflow.training", "egoflow.bench", "egoflow.api"} & packages["egoflow.evaluation"]
    assert "egoflow.training" not in packages["egoflow.api"]


def test_no_import_runs_back_up_between_the_subpackages_of_data_prep_and_cli():
    graph = package_graph(import_graph(), depth=3)
    for root in ("egoflow.data_prep.", "egoflow.cli."):
        inside = {name: targets for name, targets in graph.items() if name.startswith(root)}
        found = cycles({name: targets & inside.keys() for name, targets in inside.items()})
        assert not found, "subpackages importing each other:\n" + "\n".join(" -> ".join(c) for c in found)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(modules: dict[str, tuple[Path, bool]] | None = None) -> list[str]:
    """Where a module reaches into another module's ``_private`` names: ``from x import _y``, ``x._y`` on
    a name an import bound (a module, a class, a function of ours), and ``obj._y`` where ``_y`` is a
    private function, method or class that only other modules define (a private method of an instance)."""
    modules = _modules() if modules is None else modules
    trees = {name: ast.parse(path.read_text(), str(path)) for name, (path, _) in modules.items()}
    defined: dict[str, set[str]] = {}
    for name, tree in trees.items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and _private(node.name):
                defined.setdefault(node.name, set()).add(name)
    found = set()
    for name, tree in trees.items():
        package = name if modules[name][1] else name.rpartition(".")[0]
        bound = {}  # a local name -> the dotted name of ours it stands for
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if _known(alias.name, modules):
                        top = alias.name.split(".")[0]  # `import a.b` binds a
                        bound[alias.asname or top] = alias.name if alias.asname else top
            elif isinstance(node, ast.ImportFrom):
                source = _import_source(node, package)
                if not source or not _known(source, modules):
                    continue
                for alias in node.names:
                    if _private(alias.name) and _known(f"{source}.{alias.name}", modules) != name:
                        found.add(f"{name}: from {source} import {alias.name}")
                    bound[alias.asname or alias.name] = f"{source}.{alias.name}"
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and _private(node.attr)):
                continue
            chain, base = [], node.value
            while isinstance(base, ast.Attribute):
                chain.append(base.attr)
                base = base.value
            if isinstance(base, ast.Name) and base.id in bound:
                owner = ".".join([bound[base.id], *reversed(chain)])
                if _known(owner, modules) != name:
                    found.add(f"{name}: {owner}.{node.attr}")
            elif node.attr in defined and name not in defined[node.attr] and not (
                    isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                owners = ", ".join(sorted(defined[node.attr]))
                found.add(f"{name}: {ast.unparse(node)} ({node.attr} is private to {owners})")
    return sorted(found)


def test_no_module_uses_another_modules_private_names():
    """What another module (the benchmarks too) needs is public, with a docstring, in the module that owns it."""
    found = private_uses()
    assert not found, "private names used outside their module:\n" + "\n".join(found)


def test_the_private_name_check_sees_each_kind_of_reach(tmp_path):
    (tmp_path / "pkg").mkdir()
    files = {
        "pkg/__init__.py": '"""Docs."""\n',
        "pkg/owner.py": ("def _helper():\n    pass\n\n\nclass Thing:\n"
                         "    def _step(self):\n        return self._state\n"),
        "pkg/by_name.py": "from pkg.owner import _helper\n",
        "pkg/by_module.py": "from pkg import owner\n\nowner._helper()\n",
        "pkg/by_instance.py": "from pkg.owner import Thing\n\nThing()._step()\n",
        "pkg/fine.py": ("from pkg.owner import Thing\n\n\nclass Mine:\n"
                        "    def _own(self):\n        return Thing(), self._own\n"),
    }
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    modules = {rel[:-3].replace("/", ".").removesuffix(".__init__"): (tmp_path / rel, "__init__" in rel)
               for rel in files}  # as _modules() names them
    assert private_uses(modules) == [
        "pkg.by_instance: Thing()._step (_step is private to pkg.owner)",
        "pkg.by_module: pkg.owner._helper",
        "pkg.by_name: from pkg.owner import _helper",
    ]
