"""Compact string notation for topology test cases.

A topology is written as its types with brackets around each platoon, e.g.
``"[CAV HV CHV] CAV [CHV CHV]"``; platoon ids (the leader's index) and Z (1 = leader, ...)
follow from the brackets.  Patterns are written one per vehicle, ``-`` for the road's first.
"""

from __future__ import annotations

import numpy as np

from platoonctl.core import Topology
from platoonctl.core.types import PATTERN_NAMES, TYPE_NAMES


def parse_layout(layout: str) -> tuple[list[str], list[int], list[int], list[int]]:
    """``"[CAV HV CHV] CAV"`` -> (types, platoon_id, z, size)."""
    types: list[str] = []
    pid: list[int] = []
    z: list[int] = []
    groups: list[list[int]] = []
    current: list[int] | None = None
    for tok in layout.replace("[", " [ ").replace("]", " ] ").split():
        if tok == "[":
            assert current is None, f"nested bracket in {layout!r}"
            current = []
        elif tok == "]":
            assert current is not None and len(current) >= 2, f"bad platoon in {layout!r}"
            groups.append(current)
            current = None
        else:
            i = len(types)
            types.append(tok)
            pid.append(-1)
            z.append(0)
            if current is not None:
                current.append(i)
    assert current is None, f"unclosed bracket in {layout!r}"
    size = [0] * len(types)
    for g in groups:
        for pos, i in enumerate(g):
            pid[i], z[i], size[i] = g[0], pos + 1, len(g)
    return types, pid, z, size


def format_layout(types: list[str], z: list[int], size: list[int]) -> str:
    out = []
    for name, zi, si in zip(types, z, size, strict=True):
        out.append(("[" if zi == 1 else "") + name + ("]" if zi > 0 and zi == si else ""))
    return " ".join(out)


def normalize_layout(layout: str) -> str:
    types, _, z, size = parse_layout(layout)
    return format_layout(types, z, size)


def render_layout(types: np.ndarray, topo: Topology) -> str:
    """The layout of one computed sequence (inverse of parse_layout)."""
    names = [TYPE_NAMES[int(t)] for t in types]
    return format_layout(names, topo.z.tolist(), topo.size.tolist())


def render_patterns(topo: Topology) -> str:
    return " ".join("-" if p < 0 else PATTERN_NAMES[int(p)] for p in topo.pattern)


def parse_actions(text: str) -> list[int]:
    """``"1 1 0 1"`` -> [1, 1, 0, 1]."""
    return [int(a) for a in text.split()]
