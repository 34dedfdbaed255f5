"""Platoon topology builder (SPEC §3), vectorised over a batch of E sequences.

Input sequences are in road order, front (index 0) to back.  Each C vehicle e considers the
C vehicle f directly ahead of it (its communication target vehicle, CTV) with k H vehicles
between them.  e joins f's platoon when

1. the structure f, k*H, e is allowed (PS1: k = 0; PS2: Table 2) and e's action is 1,
2. the platoon's size after the join (the k H vehicles and e included) is <= l_max,
3. the distance from f to e is below the communication range.

Topology is built front to back, so l_max splits greedily.  A C vehicle that does not join
leads a new group that vehicles behind may join; a group of one is not a platoon.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.types import (
    IS_CONNECTED,
    NO_PATTERN,
    PATTERN_HEADWAY_S,
    PATTERN_TABLE,
    Pattern,
    VehicleType,
    check_types,
)


class Scheme(str, Enum):
    """PS1: connected platooning (C vehicles only).  PS2: hybrid platooning (H bridges)."""

    PS1 = "ps1"
    PS2 = "ps2"


class Bridging(str, Enum):
    """Which two-H bridge is allowed in PS2.

    TABLE2 (default): only CAV-H-H-CAV, so every bridged H has an adjacent CAV (Table 2).
    LOOSE: CAV-H-H-CHV and CHV-H-H-CAV too (the paper's Fig. (d) text), which breaks the
    adjacency rule for one of the two H vehicles; offered to reproduce that reading.
    """

    TABLE2 = "table2"
    LOOSE = "loose"


@dataclass(frozen=True)
class TopologyConfig:
    scheme: Scheme = Scheme.PS2
    l_max: int | None = None  # maximum platoon size [vehicles]; None = unbounded
    comm_range_m: float = 300.0  # V2V communication range d of a C vehicle [m]
    bridging: Bridging = Bridging.TABLE2

    def __post_init__(self) -> None:
        object.__setattr__(self, "scheme", Scheme(self.scheme))
        object.__setattr__(self, "bridging", Bridging(self.bridging))
        if self.l_max is not None and (int(self.l_max) != self.l_max or self.l_max < 2):
            raise ValueError(f"l_max: must be an integer >= 2 or None, got {self.l_max!r}")
        if not (np.isfinite(self.comm_range_m) and self.comm_range_m >= 0):
            raise ValueError(f"comm_range_m: must be finite and >= 0, got {self.comm_range_m!r}")


@dataclass(frozen=True)
class Topology:
    """Per-vehicle result arrays, all shaped like the input types (E, N)."""

    platoon_id: NDArray[np.int32]  # index of the platoon's leader in the sequence; -1 = none
    z: NDArray[np.int32]  # position in platoon: 0 = not in a platoon, 1 = leader, 2, ...
    size: NDArray[np.int32]  # size of the vehicle's platoon; 0 = not in a platoon
    pattern: NDArray[np.int8]  # headway pattern as follower (Pattern); NO_PATTERN for index 0
    headway_s: NDArray[np.float64]  # time headway of the pattern [s]; 0 for index 0
    joined: NDArray[np.bool_]  # the C vehicle joined the platoon ahead of it

    @property
    def in_platoon(self) -> NDArray[np.bool_]:
        return self.z > 0


#: headway a vehicle has as a platoon member after joining (H types keep theirs) [s]
_JOINED_PATTERN = np.array([Pattern.PA, Pattern.PH, Pattern.A, Pattern.H], dtype=np.int8)


def joined_headways(types: NDArray[np.int8], headways: NDArray[np.float64]) -> NDArray:
    """Time headway [s] each vehicle would keep inside a platoon (for the analytic range check)."""
    return headways[_JOINED_PATTERN[types]]


def build_topology(
    types: ArrayLike,
    actions: ArrayLike | None = None,
    config: TopologyConfig | None = None,
    *,
    spacing_m: ArrayLike | None = None,
    v_ref: float = 20.0,
    headways_s: ArrayLike | None = None,
    observable: ArrayLike | None = None,
) -> Topology:
    """Build platoons for a batch of sequences.

    types: (E, N) or (N,) VehicleType codes, front to back.
    actions: same shape, 1 = join the platoon ahead, 0 = do not; ignored for H.  None = all 1
        (which gives PS1 or PS2 according to ``config.scheme``).
    spacing_m: front-to-front distance of each vehicle to the one ahead [m] (SUMO: measured);
        column 0 is ignored.  None = the analytic model: v_ref times the joined headways.
    v_ref: reference speed for the analytic range check [m/s].
    headways_s: the six pattern headways [s] (default SPEC §4).
    observable: (E, N) bool, the integrity rule under faults (``platoonctl.core.faults``):
        False where vehicle e cannot observe every state between its CTV and itself this
        interval, so e does not join (the platoon splits there).  None = all observable.
    """
    cfg = config or TopologyConfig()
    arr = np.asarray(types)
    squeeze = arr.ndim == 1
    t = check_types(arr)
    E, N = t.shape
    T_pat = PATTERN_HEADWAY_S if headways_s is None else np.asarray(headways_s, dtype=np.float64)

    if actions is None:
        act = np.ones((E, N), dtype=bool)
    else:
        a = np.asarray(actions)
        a = a[None, :] if a.ndim == 1 else a
        if a.shape != (E, N):
            raise ValueError(f"actions: shape {a.shape} does not match types {(E, N)}")
        if a.size and not np.isin(a, (0, 1)).all():
            raise ValueError("actions: values must be 0 or 1")
        act = a.astype(bool)

    if spacing_m is None:
        if not (np.isfinite(v_ref) and v_ref >= 0):
            raise ValueError(f"v_ref: must be finite and >= 0, got {v_ref!r}")
        sp = v_ref * joined_headways(t, T_pat)
    else:
        sp = np.asarray(spacing_m, dtype=np.float64)
        sp = sp[None, :] if sp.ndim == 1 else sp
        if sp.shape != (E, N):
            raise ValueError(f"spacing_m: shape {sp.shape} does not match types {(E, N)}")
        body = sp[:, 1:]
        if body.size and (np.isnan(body).any() or (body < 0).any()):
            raise ValueError("spacing_m: distances must be >= 0 and not NaN")
        sp = sp.copy()
    sp[:, 0] = 0.0

    pos = np.arange(N)
    is_c = IS_CONNECTED[t]
    is_cav = t == VehicleType.CAV

    # nearest C vehicle strictly ahead (the CTV), -1 if none
    last_c = np.maximum.accumulate(np.where(is_c, pos, -1), axis=1)
    ctv = np.full((E, N), -1, dtype=np.int64)
    ctv[:, 1:] = last_c[:, :-1]
    has_ctv = is_c & (ctv >= 0)
    k = np.where(has_ctv, pos - ctv - 1, 0)
    rows = np.arange(E)[:, None]
    ctv_cav = np.where(has_ctv, is_cav[rows, np.maximum(ctv, 0)], False)

    allowed = k == 0
    if cfg.scheme == Scheme.PS2:
        one_h = (k == 1) & (is_cav | ctv_cav)
        if cfg.bridging == Bridging.TABLE2:
            two_h = (k == 2) & is_cav & ctv_cav
        else:
            two_h = (k == 2) & (is_cav | ctv_cav)
        allowed = allowed | one_h | two_h

    cum = np.cumsum(sp, axis=1)
    dist = cum - cum[rows, np.maximum(ctv, 0)]
    in_range = dist < cfg.comm_range_m

    wanted = has_ctv & allowed & act & in_range
    if observable is not None:
        ob = np.asarray(observable, dtype=bool)
        ob = ob[None, :] if ob.ndim == 1 else ob
        if ob.shape != (E, N):
            raise ValueError(f"observable: shape {ob.shape} does not match types {(E, N)}")
        wanted &= ob

    if cfg.l_max is None:
        joined = wanted
    else:
        joined = _greedy_lmax(wanted, is_c, ctv, k, int(cfg.l_max))

    return _assemble(t, is_c, joined, T_pat, squeeze)


def _greedy_lmax(
    wanted: NDArray[np.bool_], is_c: NDArray[np.bool_], ctv: NDArray, k: NDArray, l_max: int
) -> NDArray[np.bool_]:
    """Front-to-back greedy split: a join that would exceed l_max starts a new group instead.

    Sequential along the road (the size ahead decides), vectorised across the batch.
    """
    E, N = wanted.shape
    cnt = np.zeros((E, N), dtype=np.int64)  # group size up to and including this C vehicle
    joined = np.zeros((E, N), dtype=bool)
    rows = np.arange(E)
    fresh = is_c.astype(np.int64)
    for i in range(N):
        w = wanted[:, i]
        if not w.any():
            cnt[:, i] = fresh[:, i]
            continue
        new = cnt[rows, np.maximum(ctv[:, i], 0)] + k[:, i] + 1
        j = w & (new <= l_max)
        joined[:, i] = j
        cnt[:, i] = np.where(j, new, fresh[:, i])
    return joined


def _assemble(
    t: NDArray[np.int8],
    is_c: NDArray[np.bool_],
    joined: NDArray[np.bool_],
    T_pat: NDArray[np.float64],
    squeeze: bool,
) -> Topology:
    E, N = t.shape
    pos = np.arange(N)
    rows = np.arange(E)[:, None]
    start = is_c & ~joined
    # the next C vehicle at or behind each position (N if none)
    next_c = np.minimum.accumulate(np.where(is_c, pos, N)[:, ::-1], axis=1)[:, ::-1]
    nxt_joined = np.zeros((E, N + 1), dtype=bool)
    nxt_joined[:, :N] = joined
    member_h = ~is_c & nxt_joined[rows, next_c]
    start_idx = np.maximum.accumulate(np.where(start, pos, -1), axis=1)
    member = (is_c | member_h) & (start_idx >= 0)

    # group size: count members per (row, start index)
    key = rows * (N + 1) + (start_idx + 1)
    counts = np.bincount(key[member], minlength=E * (N + 1))
    size = np.where(member, counts[key], 0)
    in_p = size >= 2

    mc = np.cumsum(member, axis=1)
    mc_pad = np.concatenate([np.zeros((E, 1), dtype=mc.dtype), mc], axis=1)
    before = mc_pad[rows, np.maximum(start_idx, 0)]  # members strictly before the group start
    z = np.where(in_p, mc - before, 0).astype(np.int32)
    platoon_id = np.where(in_p, start_idx, -1).astype(np.int32)
    size = np.where(in_p, size, 0).astype(np.int32)

    pattern = np.full((E, N), NO_PATTERN, dtype=np.int8)
    if N > 1:
        same = (platoon_id[:, 1:] == platoon_id[:, :-1]) & (platoon_id[:, 1:] >= 0)
        lead_c = is_c[:, :-1]
        pattern[:, 1:] = PATTERN_TABLE[t[:, 1:], same.astype(np.int8), lead_c.astype(np.int8)]
    headway = np.where(pattern >= 0, T_pat[np.maximum(pattern, 0)], 0.0)

    out = Topology(platoon_id, z, size, pattern, headway, joined & is_c)
    if squeeze:
        out = Topology(*(getattr(out, f)[0] for f in Topology.__dataclass_fields__))
    return out
