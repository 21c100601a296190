"""The package's import graph, built from the source with `ast`: no cycle between packages, and
the lower layers never import the upper ones (docs/architecture.md)."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# Packages that must stay below everything that builds policies, datasets, models or reports.
LOWER = ("sim", "embodiment", "shield")
UPPER = ("data", "propose", "eval", "train", "collect", "world_model", "cli")


def _modules() -> dict[str, Path]:
    mods = {}
    for path in (SRC / "jepa_shield").rglob("*.py"):
        parts = path.relative_to(SRC).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def _imports(path: Path, mods: dict[str, Path]) -> set[str]:
    """Every jepa_shield module `path` imports, at module level or inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        out |= {n for n in names if n in mods}
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def package_graph() -> dict[str, set[str]]:
    """Top-level package (or module) -> the packages it imports."""
    mods = _modules()
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in mods.items():
        for dep in _imports(path, mods):
            if _layer(dep) != _layer(name):
                graph[_layer(name)].add(_layer(dep))
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return [*stack[stack.index(m):], m]
            if m not in state and (found := visit(m)):
                return found
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_package_graph_has_no_cycle() -> None:
    assert _cycle(package_graph()) is None, (
        f"import cycle: {' -> '.join(_cycle(package_graph()) or [])}"
    )


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}}) is None


def test_lower_layers_import_no_upper_layer() -> None:
    graph = package_graph()
    bad = {low: sorted(graph.get(low, set()) & set(UPPER)) for low in LOWER}
    assert not any(bad.values()), f"lower layers import upper ones: {bad}"


def test_no_private_name_is_imported_across_packages() -> None:
    mods = _modules()
    crossing = []
    for name, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in mods:
                if _layer(node.module) != _layer(name):
                    crossing += [f"{name}: {node.module}.{a.name}" for a in node.names
                                 if a.name.startswith("_")]
    assert not crossing, crossing


def test_the_simulator_registry_loads_no_simulator() -> None:
    import subprocess
    import sys

    code = ("import sys, jepa_shield.sim.registry; "
            "print(sorted({'mujoco', 'metaworld', 'robosuite'} & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
