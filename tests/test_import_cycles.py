"""No import cycle among the modules of forcefit, dogsim and studies, late imports included.

The walk reads every ``import`` and ``from ... import`` of every module with :mod:`ast`, also
those inside functions and ``if TYPE_CHECKING:`` blocks: a late import hides a cycle from the
interpreter, not from the design. An import of ``a.b.c`` is an edge to ``a.b.c`` and to the
packages ``a`` and ``a.b`` whose ``__init__`` runs first, except to the importing module's own
packages: those are always initialised before their submodules, so a package ``__init__`` that
imports its own submodules (re-exports) makes no cycle with them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("forcefit", "dogsim", "studies")


def module_files(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file of the packages (``a/__init__.py`` is ``a``)."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def ancestors(name: str) -> list[str]:
    """``a.b.c`` -> ``["a", "a.b"]``."""
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def imported_names(module: str, path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The dotted names an import statement may load (absolute, relative imports resolved)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        package = package[: len(package) - (node.level - 1)]
        base = ".".join([*package, base] if base else package)
    return [base, *(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")]


def import_graph(root: Path, packages: tuple[str, ...]) -> dict[str, dict[str, str]]:
    """module -> {imported module: where the first such import is (``path:line``)}."""
    modules = module_files(root, packages)
    graph: dict[str, dict[str, str]] = {name: {} for name in modules}
    for module, path in modules.items():
        own = {module, *ancestors(module)}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            for name in imported_names(module, path, node):
                while name and name not in modules:  # a name inside a module: the module
                    name = name.rpartition(".")[0]
                if not name:
                    continue  # outside the packages
                for target in (*ancestors(name), name):
                    if target in modules and target not in own:
                        graph[module].setdefault(target, f"{path.relative_to(root)}:{node.lineno}")
    return graph


def find_cycles(graph: dict[str, dict[str, str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                components.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return components


def describe(graph: dict[str, dict[str, str]], component: list[str]) -> str:
    """The imports that hold a cycle together, one per line."""
    inside = set(component)
    lines = [f"  {m} -> {t}  ({graph[m][t]})" for m in component for t in sorted(graph[m]) if t in inside]
    return "cycle among " + ", ".join(component) + ":\n" + "\n".join(lines)


def test_no_import_cycle_among_the_packages():
    graph = import_graph(ROOT, PACKAGES)
    assert len(graph) > 40  # the walk found the packages
    cycles = find_cycles(graph)
    assert not cycles, "\n".join(describe(graph, c) for c in cycles)


# -- the walk itself, on a package made for the test ----------------------------------------------


def write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_a_late_import_closes_a_cycle(tmp_path):
    write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low.py": "def f():\n    from pkg.high import g\n",
        "pkg/high.py": "from pkg import low\n",
    })
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.low"] == {"pkg.high": "pkg/low.py:2"}
    assert find_cycles(graph) == [["pkg.high", "pkg.low"]]


def test_type_checking_and_relative_imports_count(tmp_path):
    write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/sub/__init__.py": "from .a import x\n",
        "pkg/sub/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..b import y\nx = 1\n",
        "pkg/b.py": "from .sub.a import x\ny = 2\n",
    })
    graph = import_graph(tmp_path, ("pkg",))
    assert set(graph["pkg.sub.a"]) == {"pkg.b"}
    assert set(graph["pkg.b"]) == {"pkg.sub", "pkg.sub.a"}  # pkg.sub's __init__ runs first
    assert find_cycles(graph) == [["pkg.b", "pkg.sub", "pkg.sub.a"]]


def test_a_package_importing_its_own_submodules_is_no_cycle(tmp_path):
    write(tmp_path, {
        "pkg/__init__.py": "from pkg.a import x\nfrom pkg.b import y\n",
        "pkg/a.py": "x = 1\n",
        "pkg/b.py": "from pkg.a import x\nimport pkg\ny = x\n",
        "other.py": "",
    })
    graph = import_graph(tmp_path, ("pkg",))
    assert set(graph["pkg"]) == {"pkg.a", "pkg.b"}
    assert set(graph["pkg.b"]) == {"pkg.a"}  # not its own package
    assert find_cycles(graph) == []


@pytest.mark.parametrize("statement", ["import pkg.a", "from pkg import a", "from pkg.a import x"])
def test_an_outside_module_imports_the_package_init_too(tmp_path, statement):
    write(tmp_path, {
        "pkg/__init__.py": "from pkg.a import x\n",
        "pkg/a.py": "def f():\n    import app.main\nx = 1\n",
        "app/__init__.py": "",
        "app/main.py": statement + "\n",
    })
    graph = import_graph(tmp_path, ("pkg", "app"))
    assert set(graph["app.main"]) == {"pkg", "pkg.a"}
    assert find_cycles(graph) == [["app.main", "pkg", "pkg.a"]]
