"""Only platoonctl/sumo/adapter.py may import libsumo or traci (SPEC one-source rule)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BANNED = {"libsumo", "traci"}
ALLOWED = {ROOT / "platoonctl" / "sumo" / "adapter.py"}


def test_only_adapter_imports_libsumo() -> None:
    offenders = []
    for py in sorted((ROOT / "platoonctl").rglob("*.py")):
        tree = ast.parse(py.read_text(), filename=str(py))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif (isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module"
                  and node.args and isinstance(node.args[0], ast.Constant)):
                names = [str(node.args[0].value)]
            for n in names:
                if n.split(".")[0] in BANNED and py not in ALLOWED:
                    offenders.append(f"{py.relative_to(ROOT)}:{node.lineno}: {n}")
    assert offenders == []
    assert any("import libsumo" in ln for ln in next(iter(ALLOWED)).read_text().splitlines())
