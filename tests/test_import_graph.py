"""The orchestrator's modules import one another without a cycle (issue 15, item 3).

The graph is built from the source with `ast`: every ``import`` / ``from ... import`` anywhere in a module
(at the top or inside a function: a lazy import that closes a circle is still a circle in the design) that
names an ``orchestrator`` module.  A cycle is reported as its path (``a -> b -> a``).
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = "orchestrator"
ROOT = Path(__file__).resolve().parents[1] / PKG


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute name of ``from <level dots><name> import ...`` written in ``module``."""
    if level == 0:
        return name or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def import_graph() -> dict[str, set[str]]:
    """module -> the orchestrator modules it imports (anywhere in its source)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(mod, is_pkg, node.level, node.module)
                targets = [base] + [f"{base}.{a.name}" for a in node.names]   # `from . import master`
            for t in targets:
                while t and t not in mods:          # orchestrator.scene.load_scene -> orchestrator.scene
                    t = t.rpartition(".")[0]
                if t and t != mod and t != PKG:     # the package itself: imported first by every submodule
                    graph[mod].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a path [a, b, ..., a], or None (depth-first search, white/grey/black)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_cycle_finder_finds_a_cycle():
    """The checker itself: the circles issue 15 reported (cli <-> check, sweep <-> study) are found."""
    assert find_cycle({"cli": {"check"}, "check": {"cli"}}) == ["check", "cli", "check"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_graph_sees_top_level_and_lazy_imports():
    g = import_graph()
    assert f"{PKG}.cli" in g and f"{PKG}.master" in g
    assert f"{PKG}.scene" in g[f"{PKG}.cli"]            # top-level `from .scene import ...`
    assert f"{PKG}.master" in g[f"{PKG}.cli"]           # lazy `from . import master` inside cmd_run
    assert f"{PKG}.errors" in g[f"{PKG}.scene"]


def test_no_import_cycle():
    g = import_graph()
    cycle = find_cycle(g)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_cli_is_the_top():
    """No library module imports the command line (the layering of docs/architecture.md)."""
    g = import_graph()
    users = sorted(m for m, deps in g.items() if f"{PKG}.cli" in deps and m != f"{PKG}.__main__")
    assert users == []


def test_every_module_imports_alone():
    """Each module imports first in a fresh interpreter (an order-dependent import would fail here)."""
    mods = sorted(m for m in _modules() if not m.endswith("__main__"))
    code = ("import importlib, sys\n"
            "for m in sys.argv[1:]:\n"
            "    for k in [k for k in sys.modules if k == 'orchestrator' or k.startswith('orchestrator.')]:\n"
            "        del sys.modules[k]\n"
            "    importlib.import_module(m)\n")
    proc = subprocess.run([sys.executable, "-c", code, *mods], capture_output=True, text=True,
                          cwd=ROOT.parent, timeout=300)
    assert proc.returncode == 0, proc.stderr
