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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["LaneOrder", "lane_order", "spacing_front_to_front", "lane_spacing"]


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
    order = np.lexsort((-pos, lane))  # by lane, then front to back (stable on ties)
    key = lane[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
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
