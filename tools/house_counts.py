"""Counts behind issue 16 (one concept, one place), measured from the source with ``ast``.

    python tools/house_counts.py            # a table: write sites, longest functions, ...

- replace sites: calls of ``os.replace``/``os.rename`` (each is one place that makes a file
  appear atomically; one helper should hold them);
- getattr probes: ``getattr(policy, ...)``-style calls on a name containing "policy";
- "SPEC §" citations, and how many of them name a section docs/spec.md does not have;
- the five longest functions of the files the issue names.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "platoonctl"
LONG = ("sumo/runner.py", "sumo/controller.py", "train/ppo.py", "commands/evaluate.py")


def _calls(tree: ast.AST, pred) -> int:
    return sum(1 for n in ast.walk(tree) if isinstance(n, ast.Call) and pred(n))


def _is_replace(n: ast.Call) -> bool:
    f = n.func
    return (isinstance(f, ast.Attribute) and f.attr in {"replace", "rename"}
            and isinstance(f.value, ast.Name) and f.value.id == "os")


def _is_policy_probe(n: ast.Call) -> bool:
    return (isinstance(n.func, ast.Name) and n.func.id in {"getattr", "hasattr"} and n.args
            and "polic" in ast.unparse(n.args[0]).lower())


def longest(path: Path, k: int = 5) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text())
    fns = [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
           if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
    return sorted(fns, key=lambda x: -x[1])[:k]


def main() -> int:
    files = sorted(PKG.rglob("*.py"))
    trees = {p: ast.parse(p.read_text()) for p in files}
    replace = {str(p.relative_to(ROOT)): c for p, t in trees.items()
               if (c := _calls(t, _is_replace))}
    probes = sum(_calls(t, _is_policy_probe) for t in trees.values())
    cites = [m.group(1) for p in files for m in re.finditer(r"SPEC §\s*([0-9A-Za-z.]+)",
                                                            p.read_text())]
    spec = ROOT / "docs" / "spec.md"
    # "## 6. Title" and "### 8.2 Title" both name a section: strip the dot on both sides
    have = {h.rstrip(".") for h in re.findall(r"^#+\s*§?\s*([0-9A-Za-z.]+)", spec.read_text(),
                                               re.M)} if spec.exists() else set()
    missing = [c for c in cites if c.rstrip(".") not in have]
    print(f"os.replace/os.rename call sites: {sum(replace.values())} in {len(replace)} files")
    for f, c in replace.items():
        print(f"  {f}: {c}")
    print(f"getattr/hasattr probes of a policy: {probes}")
    print(f"'SPEC §' citations: {len(cites)}, naming a missing docs/spec.md section: "
          f"{len(missing)}")
    for rel in LONG:
        fns = ", ".join(f"{n} {ln}" for n, ln in longest(PKG / rel))
        print(f"longest in {rel}: {fns}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
