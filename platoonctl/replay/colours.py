"""Colour classes of the replay: vehicle type (hue) x platoon role (shade).  Pure numpy.

Each FCD record gets one class ``<family>_<role>``:

- family from the vehicle param ``platoonctl.type`` (CAV, CHV, AV, HV: every ``platoonctl run``
  sets it, on any scenario), else from the vType id ``<type>_<pattern>[@vehicle]`` of older
  runs; ``leader`` is the disturbance vehicle (param ``pattern="leader"``, or vType ``leader``);
  anything else is ``other``;
- role: ``lead`` (platoon leader), ``member`` (in a platoon behind its leader, bridged H vehicles
  included) or ``free`` (not in a platoon of two or more).

The role comes from the vehicle param ``z`` (0 = none, 1 = platoon leader, 2.. = member) when
every vehicle of the timestep has it (the scenario leader may lack it); otherwise it is reconstructed from the patterns in the vType ids (SPEC §4): a PA / PH
follower belongs to the platoon of the vehicle ahead, and the H vehicles (AV, HV) between it and
the nearest C vehicle ahead are bridged members.  A platoon's first vehicle is its leader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.replay.fcd import Fcd

FAMILIES: tuple[str, ...] = ("cav", "chv", "av", "hv", "leader", "other")
ROLES: tuple[str, ...] = ("lead", "member", "free")
H_FAMILIES = frozenset({"av", "hv"})
#: patterns of a C vehicle that follows inside its leader's platoon
MEMBER_PATTERNS = frozenset({"PA", "PH"})

#: RGB 0-255; hue = type, darkest = platoon leader, full = member, light = free
PALETTE: dict[str, dict[str, tuple[int, int, int]]] = {
    "cav": {"lead": (0, 40, 150), "member": (30, 110, 255), "free": (140, 185, 255)},
    "chv": {"lead": (0, 95, 25), "member": (20, 185, 60), "free": (150, 225, 155)},
    "av": {"lead": (160, 75, 0), "member": (255, 130, 0), "free": (255, 205, 130)},
    "hv": {"lead": (45, 45, 45), "member": (110, 110, 110), "free": (190, 190, 190)},
    "leader": {"lead": (220, 0, 0), "member": (220, 0, 0), "free": (220, 0, 0)},
    "other": {"lead": (120, 0, 160), "member": (170, 60, 210), "free": (215, 160, 235)},
}

CLASSES: tuple[str, ...] = tuple(f"{f}_{r}" for f in FAMILIES for r in ROLES)
LEADER = FAMILIES.index("leader")


def class_index(family: str, role: str) -> int:
    return FAMILIES.index(family) * len(ROLES) + ROLES.index(role)


def class_colour(index: int) -> tuple[int, int, int]:
    family, role = CLASSES[index].split("_")
    return PALETTE[family][role]


_PATTERNS = frozenset({"PA", "CA", "A", "PH", "CH", "H"})


def parse_vtype(vtype_id: str) -> tuple[str, str | None]:
    """``"cav_PA@v3"`` -> ("cav", "PA"); ``"leader"`` -> ("leader", None); a derived pattern
    vType ``"<user vType>.PA"`` -> ("other", "PA"); unknown -> ("other", None)."""
    base = vtype_id.split("@", 1)[0]
    head_d, dot, pat_d = base.rpartition(".")
    if dot and pat_d in _PATTERNS:
        fam = head_d.lower() if head_d.lower() in FAMILIES[:4] else "other"
        return fam, pat_d
    head, _, pattern = base.partition("_")
    family = head.lower()
    if family == "leader":
        return "leader", None
    if family not in FAMILIES:
        return "other", None
    return family, (pattern.upper() or None)


@dataclass(frozen=True)
class Roles:
    """Per record: family index, role index and colour class (index into CLASSES)."""

    family: NDArray[np.int8]
    role: NDArray[np.int8]
    cls: NDArray[np.int16]
    from_params: NDArray[np.bool_]  # per timestep: roles read from the platoon/z params


def road_order(fcd: Fcd, rows: NDArray[np.intp]) -> NDArray[np.intp]:
    """Rows of one timestep sorted front (largest road coordinate) to back.

    The road coordinate is the lane position when all rows are on one edge (the platoonctl
    scenarios: one straight edge), otherwise x.
    """
    coord = fcd.x[rows]
    lanes = fcd.lane[rows]
    if lanes.size and (lanes >= 0).all() and not np.isnan(fcd.pos[rows]).any():
        edges = {fcd.lanes[i].rsplit("_", 1)[0] for i in np.unique(lanes)}
        if len(edges) == 1:
            coord = fcd.pos[rows]
    return rows[np.argsort(-coord, kind="stable")]


def _roles_from_patterns(fam: list[str], pat: list[str | None]) -> tuple[NDArray, NDArray]:
    n = len(fam)
    in_platoon = np.zeros(n, dtype=bool)
    linked = np.zeros(n, dtype=bool)  # joined to the vehicle ahead
    for i in range(1, n):
        if fam[i] in H_FAMILIES or pat[i] not in MEMBER_PATTERNS:
            continue
        in_platoon[i] = linked[i] = True
        j = i - 1
        while j >= 0 and fam[j] in H_FAMILIES:  # bridged H vehicles (PS2: at most two)
            in_platoon[j] = linked[j] = True
            j -= 1
        if j >= 0:
            in_platoon[j] = True  # the communication target: member or the leader
    return in_platoon, linked


def assign_roles(fcd: Fcd) -> Roles:
    n = fcd.n_records
    parsed = [parse_vtype(v) for v in fcd.vtypes]
    fam_of_type = np.array([FAMILIES.index(f) for f, _ in parsed], dtype=np.int8)
    family = fam_of_type[fcd.vtype]
    # the platoonctl.type param names the family on any scenario's vType names
    fam_of_ptype = np.array([FAMILIES.index(t.lower()) if t.lower() in FAMILIES[:4]
                             else FAMILIES.index("other") for t in fcd.ptypes] + [0],
                            dtype=np.int8)
    # a vehicle's type does not change: its first record (written in its insertion step,
    # before the controller set the param) takes the type of its later ones
    veh_pt = np.full(len(fcd.veh_ids), -1, dtype=np.int64)
    np.maximum.at(veh_pt, fcd.veh, fcd.ptype)
    ptype = veh_pt[fcd.veh]
    has_pt = ptype >= 0
    family = np.where(has_pt, fam_of_ptype[ptype], family).astype(np.int8)
    if "leader" in fcd.patterns:
        family[fcd.pattern == fcd.patterns.index("leader")] = LEADER
    role = np.full(n, ROLES.index("free"), dtype=np.int8)
    has = fcd.has_params()
    from_params = np.zeros(fcd.times.shape[0], dtype=bool)
    # timesteps are contiguous runs of t_idx (file order)
    bounds = np.flatnonzero(np.diff(fcd.t_idx)) + 1
    starts = np.concatenate(([0], bounds))
    stops = np.concatenate((bounds, [n]))
    lead_i, member_i = ROLES.index("lead"), ROLES.index("member")
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        rows = road_order(fcd, np.arange(a, b))
        if (has[rows] | (family[rows] == LEADER)).all():
            from_params[fcd.t_idx[a]] = True
            z = fcd.z[rows]
            inp = z >= 1
            role[rows[inp]] = member_i
            role[rows[inp & (z == 1)]] = lead_i
            continue
        types = fcd.vtype[rows].tolist()
        fam = [FAMILIES[f] for f in family[rows].tolist()]
        pat = [parsed[t][1] for t in types]
        for i, p in enumerate(fcd.pattern[rows].tolist()):
            if pat[i] is None and p >= 0:  # the vType id has no pattern: use the param
                pat[i] = fcd.patterns[p].upper()
        inp, linked = _roles_from_patterns(fam, pat)
        role[rows[inp]] = member_i
        role[rows[inp & ~linked]] = lead_i
    cls = (family.astype(np.int16) * len(ROLES) + role).astype(np.int16)
    return Roles(family=family, role=role, cls=cls, from_params=from_params)
