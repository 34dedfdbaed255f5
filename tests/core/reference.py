"""A naive per-vehicle Python reading of SPEC §3-4: the oracle for the vectorised core.

Written from the SPEC's words, not from platoonctl/core/topology.py, and deliberately plain:
one pass front to back, lists and strings.  Only the data tables (type names, headways) are
shared with the package.
"""

from __future__ import annotations

from dataclasses import dataclass

C_TYPES = {"CAV", "CHV"}
#: time headway of each pattern [s] (SPEC §4)
HEADWAY = {"PA": 0.6, "PH": 0.8, "CA": 1.0, "CH": 1.2, "A": 1.4, "H": 1.8}
#: headway a vehicle keeps as a platoon member, for the analytic distance (v_ref x headways)
MEMBER_HEADWAY = {"CAV": 0.6, "CHV": 0.8, "AV": 1.4, "HV": 1.8}


@dataclass
class RefTopology:
    platoon_id: list[int]
    z: list[int]
    size: list[int]
    pattern: list[str | None]
    joined: list[bool]


def allowed_structure(front: str, n_h: int, back: str, scheme: str, bridging: str) -> bool:
    """May `back` join `front` across n_h H vehicles?  (SPEC §3, Table 2)"""
    if n_h == 0:
        return True
    if scheme == "ps1":
        return False
    if n_h == 1:  # CAV-H-CHV, CHV-H-CAV, CAV-H-CAV; never CHV-H-CHV
        return front == "CAV" or back == "CAV"
    if n_h == 2:  # CAV-H-H-CAV; loose also CAV-H-H-CHV and CHV-H-H-CAV
        if bridging == "loose":
            return front == "CAV" or back == "CAV"
        return front == "CAV" and back == "CAV"
    return False  # three or more H in a row never form


def reference_topology(
    types: list[str],
    actions: list[int] | None = None,
    *,
    scheme: str = "ps2",
    l_max: int | None = None,
    comm_range: float = 300.0,
    bridging: str = "table2",
    spacing: list[float] | None = None,
    v_e: float = 20.0,
) -> RefTopology:
    n = len(types)
    if actions is None:
        actions = [1] * n
    if spacing is None:  # analytic model: v_ref times the headway each follower would keep
        spacing = [v_e * MEMBER_HEADWAY[t] for t in types]

    groups: list[list[int]] = []
    joined = [False] * n
    current: list[int] = []  # the open group (the last C vehicle is its tail)
    last_c = -1  # the CTV of the next C vehicle
    h_between: list[int] = []
    for i, t in enumerate(types):
        if t not in C_TYPES:
            h_between.append(i)
            continue
        join = False
        if last_c >= 0 and actions[i] == 1:
            distance = 0.0
            for j in range(last_c + 1, i + 1):  # front to back
                distance += spacing[j]
            join = (
                allowed_structure(types[last_c], len(h_between), t, scheme, bridging)
                and (l_max is None or len(current) + len(h_between) + 1 <= l_max)
                and distance < comm_range
            )
        if join:
            current.extend(h_between)
            current.append(i)
            joined[i] = True
        else:
            if current:
                groups.append(current)
            current = [i]
        h_between = []
        last_c = i
    if current:
        groups.append(current)

    platoon_id, z, size = [-1] * n, [0] * n, [0] * n
    for g in groups:
        if len(g) < 2:
            continue
        for pos, i in enumerate(g):
            platoon_id[i], z[i], size[i] = g[0], pos + 1, len(g)

    pattern: list[str | None] = [None] * n
    for i in range(1, n):
        follower, leader = types[i], types[i - 1]
        same = platoon_id[i] >= 0 and platoon_id[i] == platoon_id[i - 1]
        if follower == "AV":
            pattern[i] = "A"
        elif follower == "HV":
            pattern[i] = "H"
        elif follower == "CAV":
            pattern[i] = "PA" if same else ("CA" if leader in C_TYPES else "A")
        else:  # CHV
            pattern[i] = "PH" if same else ("CH" if leader in C_TYPES else "H")
    return RefTopology(platoon_id, z, size, pattern, joined)


def reference_capacity(patterns: list[str | None], v: float = 20.0, s0: float = 2.0,
                       length: float = 5.0) -> float:
    """C = 3600 v / mean over pairs of (v T_j + s0 + L) [veh/h]."""
    pairs = [p for p in patterns if p is not None]
    mean = sum(v * HEADWAY[p] + s0 + length for p in pairs) / len(pairs)
    return 3600.0 * v / mean
