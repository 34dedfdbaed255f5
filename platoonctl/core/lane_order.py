"""The lane order: which vehicle drives behind which, from the measured lane and position.

One vehicle order per lane, front to back, kept as one array in which each lane's vehicles
are a contiguous block (lanes in ascending key order, each block sorted by decreasing
position).  The controller's struct of arrays, the topology, the observations and the laws
all work on this array; ``LaneOrder.starts`` says where each lane's block begins, so that
nothing ever links the last vehicle of one lane to the first of the next.

A single-lane road is one block: ``lane_order`` then gives exactly the order the single-lane
controller always used (a stable sort by decreasing position).  Pure numpy, no SUMO.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.observation import build_observations
from platoonctl.core.topology import Topology, TopologyConfig, build_topology

__all__ = ["LaneOrder", "lane_order", "spacing_front_to_front", "lane_spacing", "lane_topology",
           "lane_observations", "lane_ctv"]


@dataclass(frozen=True)
class LaneOrder:
    """The rows of the lane blocks (see the module doc)."""

    order: NDArray[np.intp]  # input index of each row
    lane: NDArray[np.int64]  # lane key of each row
    starts: NDArray[np.intp]  # first row of each lane block (ascending; starts[0] = 0)

    @property
    def n_lanes(self) -> int:
        return len(self.starts)

    def first_in_lane(self) -> NDArray[np.bool_]:
        """Rows with no vehicle ahead in their lane."""
        out = np.zeros(len(self.order), dtype=bool)
        out[self.starts] = True
        return out

    def blocks(self) -> list[slice]:
        """One slice of rows per lane block."""
        ends = np.append(self.starts[1:], len(self.order))
        return [slice(int(a), int(b)) for a, b in zip(self.starts, ends, strict=True)]


def lane_order(lane: NDArray[np.int64] | None, pos: NDArray[np.float64]) -> LaneOrder:
    """The lane blocks of vehicles at lane keys ``lane`` (None: one lane) and positions
    ``pos`` (distance along the road of the front bumper [m])."""
    n = len(pos)
    if lane is None or n == 0 or (lane == lane[0]).all():
        if n < 2 or (pos[:-1] >= pos[1:]).all():  # already front to back (the usual case)
            order = np.arange(n)
        else:
            order = np.argsort(-pos, kind="stable")
        key = np.zeros(n, dtype=np.int64) if lane is None or n == 0 else lane[order]
        return LaneOrder(order, key, np.zeros(min(n, 1), dtype=np.intp))
    d = lane[1:] - lane[:-1]
    if (d >= 0).all() and ((d > 0) | (pos[:-1] >= pos[1:])).all():
        order = np.arange(n)  # already in lane blocks, front to back (the usual case)
    else:
        order = np.lexsort((-pos, lane))  # by lane, then front to back (stable on ties)
    key = lane[order]
    starts = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
    return LaneOrder(order, key, starts)


def spacing_front_to_front(pos: NDArray[np.float64]) -> NDArray[np.float64]:
    """Front-to-front distance of each vehicle to the one ahead (one lane, front to back);
    [0] = 0."""
    sp = np.zeros_like(pos)
    sp[1:] = np.maximum(pos[:-1] - pos[1:], 0.0)
    return sp


def lane_spacing(pos: NDArray[np.float64], starts: NDArray[np.intp]) -> NDArray[np.float64]:
    """``spacing_front_to_front`` of every lane block (0 for each lane's first vehicle)."""
    sp = spacing_front_to_front(pos)
    sp[starts] = 0.0
    return sp


def lane_topology(types: NDArray[np.int8], actions: NDArray[np.int8], cfg: TopologyConfig,
                  starts: NDArray[np.intp], spacing_m: NDArray[np.float64],
                  observable: NDArray[np.bool_] | None = None,
                  in_range: NDArray[np.bool_] | None = None,
                  cache: dict[bytes, Topology] | None = None) -> Topology:
    """``build_topology`` of every lane block, as one topology over the rows (platoon ids are
    rows of the whole array; no platoon crosses a lane).  One block: ``build_topology``.

    ``in_range`` + ``cache``: a lane's topology is a function of its types, its actions and
    its range checks (``in_range``, per row: the CTV within range), so a lane whose three
    are those of a lane built before is taken from ``cache`` (the caller's dict; bounded
    here) instead of being built again.  Without observable only."""
    if len(starts) <= 1:
        return build_topology(types, actions, cfg, spacing_m=spacing_m, observable=observable)
    ends = np.append(starts[1:], len(types))
    use = cache is not None and in_range is not None and observable is None
    if use and len(cache) > LANE_CACHE_SIZE:  # type: ignore[arg-type]
        cache.clear()  # type: ignore[union-attr]
    parts = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        key = None
        if use:
            key = types[a:b].tobytes() + b"|" + actions[a:b].tobytes() + b"|" + \
                in_range[a:b].tobytes()  # type: ignore[index]
            hit = cache.get(key)  # type: ignore[union-attr]
            if hit is not None:
                parts.append(hit)
                continue
        p = build_topology(types[a:b], actions[a:b], cfg, spacing_m=spacing_m[a:b],
                           observable=None if observable is None else observable[a:b])
        if key is not None:
            cache[key] = p  # type: ignore[index]
        parts.append(p)
    pid = np.concatenate([np.where(p.platoon_id >= 0, p.platoon_id + a, -1)
                          for p, a in zip(parts, starts.tolist(), strict=True)])
    return Topology(platoon_id=pid.astype(parts[0].platoon_id.dtype),
                    z=np.concatenate([p.z for p in parts]),
                    size=np.concatenate([p.size for p in parts]),
                    pattern=np.concatenate([p.pattern for p in parts]),
                    headway_s=np.concatenate([p.headway_s for p in parts]),
                    joined=np.concatenate([p.joined for p in parts]))


#: lane topologies a ``lane_topology`` cache keeps before it starts afresh (memory bound)
LANE_CACHE_SIZE = 4096


def lane_observations(types: NDArray[np.int8], z: NDArray, headway_s: NDArray,
                      starts: NDArray[np.intp], lane_v_e: Sequence[float] | None = None,
                      **context: object) -> NDArray[np.float32]:
    """``build_observations`` of every lane block (predecessor, follower and the local mix
    within range all of the vehicle's own lane), one row per vehicle.  ``lane_v_e``: the
    v_e of each block (observation version 2; None: ``context``'s one v_e everywhere)."""
    sp = context.get("spacing_m")
    per_lane_v = lane_v_e is not None and "v_e" in context
    if len(starts) <= 1:
        if per_lane_v and len(starts):
            context = {**context, "v_e": float(lane_v_e[0])}  # type: ignore[index]
        return build_observations(types, z, headway_s, **context)  # type: ignore[arg-type]
    ends = np.append(starts[1:], len(types))
    out = []
    for j, (a, b) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        ctx = dict(context)
        if sp is not None:
            ctx["spacing_m"] = np.asarray(sp)[a:b]
        if per_lane_v:
            ctx["v_e"] = float(lane_v_e[j])  # type: ignore[index]
        out.append(build_observations(types[a:b], z[a:b], headway_s[a:b],
                                      **ctx))  # type: ignore[arg-type]
    return np.concatenate(out)


def lane_ctv(connected: NDArray[np.bool_], starts: NDArray[np.intp]) -> NDArray[np.int64]:
    """Each row's CTV: the nearest connected vehicle ahead in its own lane (-1 = none)."""
    n = len(connected)
    rows = np.arange(n)
    last_c = np.maximum.accumulate(np.where(connected, rows, -1))
    ctv = np.full(n, -1, dtype=np.int64)
    ctv[1:] = last_c[:-1]
    if len(starts) > 1:
        block_start = starts[np.searchsorted(starts, rows, side="right") - 1]
        ctv[ctv < block_start] = -1
    return ctv
