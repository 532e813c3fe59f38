"""The import structure: one way from the bottom up, no cycles, small modules.

Every import is counted, function-local and ``TYPE_CHECKING`` ones too, read
from the source with :mod:`ast` (nothing is imported).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("posture_align", "allocation", "dynamics", "planner", "verification", "studies")
#: The modules every package may import: the exceptions and the version.
BOTTOM = {"posture_align.errors", "posture_align.version"}
#: What each package may import besides itself and BOTTOM (the layer order).
ALLOWED = {
    "allocation": set(),
    "dynamics": {"allocation"},
    "planner": {"allocation", "dynamics"},
    "verification": {"allocation", "dynamics"},
    "studies": {"allocation", "dynamics", "planner", "verification"},
    "posture_align": {"allocation", "dynamics", "planner", "verification", "studies"},
}
#: "About 600 lines" (the issue's bound on a module).
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports (resolved to the longest known module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            targets = [module] + [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_checker_sees_a_cycle():
    # The checks below can fail: a made-up graph with a cycle is found.
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_cycle():
    # A module and its own package __init__ re-exporting it is not a cycle.
    graph = {
        m: {t for t in ts if t != m.rpartition(".")[0] and m != t.rpartition(".")[0]}
        for m, ts in GRAPH.items()
    }
    assert _cycles(graph) == []


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_run_one_way(package):
    wrong = sorted(
        f"{m} imports {t}"
        for m, ts in GRAPH.items()
        if m.split(".")[0] == package
        for t in ts
        if t.split(".")[0] != package
        and t not in BOTTOM
        and t.split(".")[0] not in ALLOWED[package]
    )
    assert wrong == []


def test_bottom_modules_import_nothing_of_the_project():
    for name in BOTTOM:
        assert GRAPH[name] == set(), name


def test_no_allocation_strategy_depends_on_the_driver():
    users = sorted(
        m
        for m, ts in GRAPH.items()
        if m.startswith("allocation") and any(t.startswith("dynamics") for t in ts)
    )
    assert users == []


def test_the_commands_are_imported_by_the_cli_alone():
    importers = sorted(
        m
        for m, ts in GRAPH.items()
        if not m.startswith("studies.commands") and m != "studies.cli"
        if any(t.startswith("studies.commands") for t in ts)
    )
    assert importers == []


def test_no_module_over_600_lines():
    long = {
        m: n
        for m, p in MODULES.items()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert long == {}
