"""The package's layering, read from its source with ``ast`` (issue 16: no import loops).

The graph counts every import, including the ones inside functions (a deferred import
still ties two modules together; deferring only hides the loop from Python's loader).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "platoonctl"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _absolute(node: ast.ImportFrom, here: str, is_package: bool) -> str:
    """The module an ``from ... import`` names, relative imports resolved against ``here``."""
    if not node.level:
        return node.module or ""
    base = here.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imported_names(path: Path) -> set[str]:
    """Every dotted name ``path`` imports (``from a import b`` gives ``a`` and ``a.b``)."""
    here = module_name(path)
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            mod = _absolute(node, here, path.name == "__init__.py")
            names.add(mod)
            names.update(f"{mod}.{alias.name}" for alias in node.names)
    return names


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (names resolved to existing modules)."""
    files = {module_name(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        # ``from pkg import name`` names a module only when ``pkg.name`` is one
        graph[mod] = {n for n in imported_names(path) if n in files and n != mod}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle as a list of modules (first == last), or [] when there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    stack: list[str] = []

    def visit(mod: str) -> list[str]:
        state[mod] = 1
        stack.append(mod)
        for dep in sorted(graph.get(mod, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[mod] = 2
        return []

    for mod in sorted(graph):
        if mod not in state and (found := visit(mod)):
            return found
    return []


def _drop_package_inits(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Edges into a package's ``__init__`` dropped: importing ``pkg.mod`` runs ``pkg`` first,
    but a re-exporting ``__init__`` is not a dependency of the modules it re-exports."""
    packages = {m for m in graph if (PKG.parent / m.replace(".", "/") / "__init__.py").exists()}
    return {m: deps - packages for m, deps in graph.items()}


def test_the_import_graph_has_no_cycle():
    cycle = find_cycle(_drop_package_inits(import_graph()))
    assert not cycle, " -> ".join(cycle)


def test_core_imports_nothing_of_the_rest_of_the_package():
    outside = {mod: sorted(d for d in deps if not d.startswith("platoonctl.core"))
               for mod, deps in import_graph().items() if mod.startswith("platoonctl.core")}
    assert not {m: d for m, d in outside.items() if d}, outside


def test_only_the_adapter_imports_libsumo_or_traci():
    users = sorted(module_name(p) for p in PKG.rglob("*.py")
                   if {n.split(".")[0] for n in imported_names(p)} & {"libsumo", "traci"})
    assert users == ["platoonctl.sumo.adapter"], users


def test_only_the_entry_points_import_the_command_line_layer():
    """Experiments, training and the runtime call the library (e.g. ``sumo.runner.run``), never
    the CLI: ``cli``, ``commands`` and ``options`` are imported only by themselves and
    ``__main__``."""
    cli_layer = ("platoonctl.cli", "platoonctl.commands", "platoonctl.options")
    users = {mod: sorted(d for d in deps if d.startswith(cli_layer))
             for mod, deps in import_graph().items()
             if not mod.startswith(cli_layer) and mod != "platoonctl.__main__"}
    assert not {m: d for m, d in users.items() if d}, users


def test_outdir_imports_nothing_of_training():
    deps = import_graph()["platoonctl.outdir"]
    assert not [d for d in deps if d.startswith(("platoonctl.train", "platoonctl.schema"))], deps


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) == []
