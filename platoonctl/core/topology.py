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
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.types import (
    IS_CONNECTED,
    NO_PATTERN,
    PATTERN_HEADWAY_S,
    PATTERN_TABLE,
    Pattern,
    VehicleType,
    check_types,
)


class Scheme(StrEnum):
    """PS1: connected platooning (C vehicles only).  PS2: hybrid platooning (H bridges)."""

    PS1 = "ps1"
    PS2 = "ps2"


class Bridging(StrEnum):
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
        for name, enum in (("scheme", Scheme), ("bridging", Bridging)):
            value = getattr(self, name)
            try:
                object.__setattr__(self, name, enum(value))
            except ValueError:
                choices = ", ".join(e.value for e in enum)
                raise ValueError(f"{name}: must be one of {choices}, got {value!r}") from None
        lm = self.l_max
        if lm is not None and (
            isinstance(lm, bool)
            or not isinstance(lm, int | float | np.number)
            or not np.isfinite(lm)
            or int(lm) != lm
            or lm < 2
        ):
            raise ValueError(f"l_max: must be an integer >= 2 or None, got {lm!r}")
        r = self.comm_range_m
        if isinstance(r, bool) or not isinstance(r, int | float | np.number) or not (
            np.isfinite(r) and r >= 0
        ):
            raise ValueError(f"comm_range_m: must be a finite number >= 0 [m], got {r!r}")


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
    v_e: float = V_E_DEFAULT_MS,
    headways_s: ArrayLike | None = None,
    observable: ArrayLike | None = None,
) -> Topology:
    """Build platoons for a batch of sequences.

    types: (E, N) or (N,) VehicleType codes, front to back.
    actions: same shape, 1 = join the platoon ahead, 0 = do not; ignored for H.  None = all 1
        (which gives PS1 or PS2 according to ``config.scheme``).
    spacing_m: front-to-front distance of each vehicle to the one ahead [m] (SUMO: measured);
        column 0 is ignored.  None = the analytic model: v_e times the joined headways.
    v_e: operating speed of the analytic range check [m/s].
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
    if T_pat.shape != PATTERN_HEADWAY_S.shape or not (np.isfinite(T_pat) & (T_pat > 0)).all():
        raise ValueError(f"headways_s: need 6 positive headways [s], got {headways_s!r}")

    a_c = None  # actions of the C vehicles (compressed), None = all 1
    if actions is not None:
        a = np.asarray(actions)
        a = a[None, :] if a.ndim == 1 else a
        if a.shape != (E, N):
            raise ValueError(f"actions: shape {a.shape} does not match types {(E, N)}")
        if a.size and not np.isin(a, (0, 1)).all():
            raise ValueError("actions: values must be 0 or 1")
        a_c = a.astype(bool, copy=False).ravel()

    if spacing_m is None:
        if not (np.isfinite(v_e) and v_e >= 0):
            raise ValueError(f"v_e (alias v_ref): must be finite and >= 0, got {v_e!r}")
        sp = None
    else:
        sp = np.asarray(spacing_m, dtype=np.float64)
        sp = sp[None, :] if sp.ndim == 1 else sp
        if sp.shape != (E, N):
            raise ValueError(f"spacing_m: shape {sp.shape} does not match types {(E, N)}")
        body = sp[:, 1:]
        if body.size and (np.isnan(body).any() or (body < 0).any()):
            raise ValueError("spacing_m: distances must be >= 0 and not NaN")
        sp = sp.ravel()

    # Everything below works on the C vehicles only ("compressed", in road order, all rows
    # concatenated): an H vehicle has no decision, and what lies between two consecutive C
    # vehicles of a row is fully described by their global positions.
    tf = t.ravel()
    gc = np.flatnonzero(tf <= VehicleType.CHV)  # global index of each C vehicle
    n = gc.size
    tc = tf.take(gc)
    cav = tc == VehicleType.CAV
    # the C vehicle ahead (CTV) is the previous one, except for the first C of each row
    has_ctv = np.ones(n, dtype=bool)
    firsts = np.searchsorted(gc, np.arange(E) * N)
    has_ctv[firsts[firsts < n]] = False
    k = np.zeros(n, dtype=np.int64)  # H vehicles between the CTV and this C vehicle
    ctv_cav = np.zeros(n, dtype=bool)
    if n > 1:
        k[1:] = gc[1:] - gc[:-1] - 1
        ctv_cav[1:] = cav[:-1]

    allowed = k == 0
    if cfg.scheme == Scheme.PS2:
        one_h = (k == 1) & (cav | ctv_cav)
        if cfg.bridging == Bridging.TABLE2:
            two_h = (k == 2) & cav & ctv_cav
        else:
            two_h = (k == 2) & (cav | ctv_cav)
        allowed = allowed | one_h | two_h
    wanted = has_ctv & allowed
    if a_c is not None:
        wanted &= a_c.take(gc)
    if observable is not None:
        ob = np.asarray(observable, dtype=bool)
        ob = ob[None, :] if ob.ndim == 1 else ob
        if ob.shape != (E, N):
            raise ValueError(f"observable: shape {ob.shape} does not match types {(E, N)}")
        wanted &= ob.ravel().take(gc)

    # Distance f -> e summed directly over the (at most 3) spacings of an allowed structure,
    # front to back.  (Not cumsum differences: those depend on the position along the road
    # through rounding at exact range ties, and one infinite spacing would turn every later
    # difference into inf - inf = NaN.)  Columns 0 are never read: a row's first C vehicle
    # has no CTV.
    g1 = np.maximum(gc - 1, 0)
    g2 = np.maximum(gc - 2, 0)
    if sp is None:  # analytic: v_e times the headway each follower keeps in the platoon
        per_type = v_e * T_pat[_JOINED_PATTERN]
        s0, s1, s2 = per_type.take(tc), per_type.take(tf.take(g1)), per_type.take(tf.take(g2))
    else:
        s0, s1, s2 = sp.take(gc), sp.take(g1), sp.take(g2)
    dist = np.where(k >= 2, s2 + s1, np.where(k >= 1, s1, 0.0)) + s0
    wanted &= dist < cfg.comm_range_m

    joined_c = wanted if cfg.l_max is None else _greedy_lmax(wanted, k, int(cfg.l_max))
    return _assemble(t, gc, joined_c, T_pat, squeeze)


def _greedy_lmax(wanted: NDArray[np.bool_], k: NDArray[np.int64], l_max: int) -> NDArray:
    """Front-to-back greedy split of the chains of wanted joins at l_max.

    wanted, k: per C vehicle (compressed order).  A chain is a C vehicle that does not want
    to join followed by the C vehicles that do; a join adds k + 1 vehicles.  With csum the
    running total of those sizes (strictly increasing, since every C vehicle adds >= 1), the
    group that starts at s holds j iff csum[j] - csum[s] + 1 <= l_max, so the next split is
    one searchsorted away.  The loop jumps from split to split in all chains of all
    sequences at once: it runs (most splits in one chain) times, not N times; chains that
    fit l_max whole are never visited.
    """
    n = wanted.size
    if n == 0:
        return wanted
    csum = np.cumsum(np.where(wanted, k + 1, 1))
    starts = np.flatnonzero(~wanted)  # index 0 always starts a chain (no CTV)
    ends = np.append(starts[1:], n)  # exclusive
    long = csum[ends - 1] - csum[starts] + 1 > l_max
    if not long.any():
        return wanted
    joined = wanted.copy()
    s, e = starts[long], ends[long]
    while s.size:
        nxt = np.searchsorted(csum, csum[s] + (l_max - 1), side="right")  # first overflow
        split = nxt < e
        s, e = nxt[split], e[split]
        joined[s] = False  # refused: this C vehicle starts a new group
    return joined


def _assemble(
    t: NDArray[np.int8],
    gc: NDArray[np.int64],
    joined_c: NDArray[np.bool_],
    T_pat: NDArray[np.float64],
    squeeze: bool,
) -> Topology:
    E, N = t.shape
    total = E * N
    # groups: a C vehicle that did not join starts one; it ends at the last C vehicle before
    # the next start.  Groups are contiguous, so the H vehicles inside are [lead, tail].
    sidx = np.flatnonzero(~joined_c)
    lead = gc[sidx]
    tail = gc[np.append(sidx[1:], gc.size) - 1] if sidx.size else lead
    gsize = tail - lead + 1
    plat = gsize >= 2
    lead, psize = lead[plat], gsize[plat]

    # scatter the platoons (disjoint ranges) into the per-vehicle arrays
    m = int(psize.sum())
    before = np.cumsum(psize) - psize
    z_in = np.arange(1, m + 1, dtype=np.int64) - np.repeat(before, psize)
    where = np.repeat(lead, psize) + z_in - 1
    z = np.zeros(total, dtype=np.int32)
    z[where] = z_in
    size = np.zeros(total, dtype=np.int32)
    size[where] = np.repeat(psize, psize)
    platoon_id = np.full(total, -1, dtype=np.int32)
    platoon_id[where] = np.repeat(lead % max(N, 1), psize)
    joined = np.zeros(total, dtype=bool)
    joined[gc] = joined_c
    z, size, platoon_id, joined = (x.reshape(E, N) for x in (z, size, platoon_id, joined))

    # pattern = PATTERN_TABLE[follower type, same platoon as leader, leader connected];
    # inside a contiguous platoon "same platoon as the vehicle ahead" is simply z > 1
    pattern = np.full((E, N), NO_PATTERN, dtype=np.int8)
    if N > 1:
        code = t[:, 1:] << 2
        code |= (z[:, 1:] > 1).view(np.int8) << 1
        code |= (t[:, :-1] <= VehicleType.CHV).view(np.int8)
        pattern[:, 1:] = _PATTERN_FLAT.take(code)
    headway = np.concatenate(([0.0], T_pat)).take(pattern + 1)

    out = Topology(platoon_id, z, size, pattern, headway, joined)
    if squeeze:
        out = Topology(*(getattr(out, f)[0] for f in Topology.__dataclass_fields__))
    return out


_PATTERN_FLAT = PATTERN_TABLE.ravel()  # index: type * 4 + same * 2 + leader connected
# the connected types are the codes <= CHV (a comparison is much cheaper than a table lookup)
assert (IS_CONNECTED == (np.arange(len(IS_CONNECTED)) <= VehicleType.CHV)).all()
