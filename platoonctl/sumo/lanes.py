"""Platoons on a multi-lane road: lane changes, cut-ins, splits and the lane-change options.

The controller keeps one vehicle order per lane (``core.lane_order``) and builds the topology
of every lane each round; this module holds what a multi-lane road adds to that:

- **Lane changes** are seen as a vehicle's lane key changing between two reads; the
  controller re-plans at once (the lane order changed).  A vehicle that changed lane leaves
  its platoon in the carried topology: it is never in two platoons (it is re-planned in its
  new lane only).
- **Cut-ins**: a vehicle that appears between two members of one platoon (from another lane,
  or from the on-ramp) splits it.  The member behind it is *held off*: its join is declined
  (it falls back to its own law: a CAV to ACC, pattern A; a CHV to its human model, H) until
  the gap behind the cut-in vehicle has opened to that law's headway (or ``HOLD_OFF_MAX_S``
  passed); then the policy decides its join again (the platoon re-forms if it says so).
- **Splits**: a platoon whose remaining members are in more than one platoon (or alone) after
  a round counts as one split (cut-ins, lane changes, the policy's own decisions).
- **Lane-change options** (``LaneChange``) for what platoon members may do:

  - ``free``: SUMO's lane-change model decides for every vehicle (platoonctl sets nothing);
  - ``hold``: a platoon follower gets SUMO lane-change mode ``FOLLOWER_LC_MODE`` (514, as
    simpla's followers: strategic changes only, i.e. the ones its route needs; no speed-gain,
    cooperative or keep-right changes) while it is a follower, its own mode again after;
  - ``leave-first``: as hold, and a follower whose lane-change model wants to change lane
    (``getLaneChangeState`` without TraCI's veto) first leaves its platoon: its join is
    declined, so it leads the rest of its platoon behind it, drives on its own law, and is
    released to its own lane-change mode; the lane change follows with SUMO's model.

  A **leader's lane change splits** the platoon (its followers stay in their lane; the first
  of them leads the rest): the members never follow a leader across lanes.  Why: a
  whole-platoon lane change needs every member's gap in the target lane checked before the
  leader moves (Plexe collided until it did, eclipse-sumo/sumo#14395), and followers that
  track the leader's lane change on the upstream edge where a downstream edge adds a lane
  (eclipse-sumo/sumo#11276) break the platoon anyway.  Leaders keep their own mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from itertools import repeat
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.topology import Topology
from platoonctl.core.types import IS_CONNECTED, Pattern
from platoonctl.sumo.inputs import RAMP_KEY_STRIDE

if TYPE_CHECKING:
    from platoonctl.sumo.adapter import SumoAdapter


class LaneChange(StrEnum):
    FREE = "free"
    HOLD = "hold"
    LEAVE_FIRST = "leave-first"


#: SUMO lane-change mode of a held follower: strategic changes only (bits 0-1 = 2), no
#: cooperative / speed-gain / keep-right changes, avoid collisions (bits 8-9 = 2); simpla's
#: follower mode
FOLLOWER_LC_MODE = 514
#: SUMO's default lane-change mode (a vehicle released from a hold gets it back)
DEFAULT_LC_MODE = 1621
#: longest a held-off vehicle waits for its gap to open before the policy decides again [s]
HOLD_OFF_MAX_S = 30.0
#: longest a leave-first member stays out of platoons waiting for its lane change [s]
LEAVE_MAX_S = 10.0
#: demoted pattern (its own law) of a held-off vehicle, per type (CAV, CHV; others: -)
_OWN = np.array([Pattern.A, Pattern.H, -1, -1], dtype=np.int8)


@dataclass
class LaneStats:
    """Per lane key: sums over control rounds (the summary turns them into means)."""

    rounds: int = 0
    vehicles: int = 0  # vehicle-rounds in the lane
    platooned: int = 0  # vehicle-rounds in a platoon of size >= 2
    platoons: int = 0  # platoon-rounds (size >= 2)
    max_size: int = 0


@dataclass
class LaneMonitor:
    """What the controller's lanes need between rounds (see the module doc)."""

    option: LaneChange
    headways: NDArray[np.float64]  # pattern headways [s]
    l_max: int | None = None
    lane_changes: int = 0
    ramp_merges: int = 0  # ramp lane -> main-line lane (not a lane change of the model)
    cut_ins: int = 0  # a vehicle between two members of one platoon
    splits: int = 0
    leave_first: int = 0  # members that left their platoon before a lane change
    held_lc: set[str] = field(default_factory=set)  # vehicles under FOLLOWER_LC_MODE
    hold_off: dict[str, float] = field(default_factory=dict)  # vehicle -> held since [s]
    #: leave-first: vehicle -> since when its joins are declined [s] (until it changed lane,
    #: or LEAVE_MAX_S passed without a lane change: then it may join again)
    leaving: dict[str, float] = field(default_factory=dict)
    per_lane: dict[int, LaneStats] = field(default_factory=dict)
    max_per_lane_size: int = 0
    opened_without_emergency: int = 0  # hold-offs released because the gap opened
    timed_out: int = 0  # hold-offs released by HOLD_OFF_MAX_S
    #: ``account``'s last inputs (topology, lane, starts: identity) and per-lane counts
    _account_last: tuple | None = field(default=None, repr=False)
    _rows_ids: list[str] | None = field(default=None, repr=False)
    _rows_of: dict[str, int] = field(default_factory=dict, repr=False)

    @property
    def busy(self) -> bool:
        """Some join is vetoed (hold-off, leave-first): every round decides again."""
        return bool(self.hold_off or self.leaving)

    # -- a new lane order
    def reorder(self, old_ids: list[str], old_lane: NDArray[np.int64] | None, ids: list[str],
                lane: NDArray[np.int64], carried: Topology | None, old_topo: Topology | None,
                t: float) -> Topology | None:
        """Count lane changes and cut-ins of the new order; the carried topology with every
        vehicle that changed lane taken out of its platoon (it is re-planned in its new lane
        only)."""
        n = len(ids)
        key = np.asarray(lane, dtype=np.int64)
        # each new row's row in the old order (-1: new on the road), one C-level dict pass
        old_row = dict(zip(old_ids, range(len(old_ids)), strict=True))
        src = np.fromiter(map(old_row.get, ids, repeat(-1)), dtype=np.int64, count=n)
        seen = src >= 0
        changed = np.zeros(n, dtype=bool)
        if old_lane is not None and len(old_lane) == len(old_ids):
            was = np.where(seen, np.asarray(old_lane, dtype=np.int64)[np.maximum(src, 0)], key)
            changed = seen & (was != key)
            main = key < RAMP_KEY_STRIDE
            self.ramp_merges += int(np.count_nonzero(changed & main & (was >= RAMP_KEY_STRIDE)))
            self.lane_changes += int(np.count_nonzero(changed & main & (was < RAMP_KEY_STRIDE)))
            if self.leaving:
                for k in np.flatnonzero(changed).tolist():
                    self.leaving.pop(ids[k], None)
        # a vehicle between two members of one (old) platoon: a cut-in.  ``lead``: the old
        # row of each new row's old platoon leader (platoons of >= 2 only; -1 none)
        if old_topo is not None and len(old_topo.z) == len(old_ids) and n >= 3:
            pid = old_topo.platoon_id.astype(np.int64)
            old_lead = np.where((pid >= 0) & (old_topo.size >= 2), pid, -1)
            lead = np.where(seen, old_lead[np.maximum(src, 0)], -1)
            a, v, b = lead[:-2], lead[1:-1], lead[2:]
            same = (key[:-2] == key[1:-1]) & (key[2:] == key[1:-1])
            for k in (np.flatnonzero(same & (a >= 0) & (b == a) & (v != a)) + 1).tolist():
                self.cut_ins += 1
                self.hold_off[ids[k + 1]] = t
        if carried is None or not changed.any():
            return carried
        pid = carried.platoon_id.copy()
        z = carried.z.copy()
        joined = carried.joined.copy()
        pid[changed], z[changed], joined[changed] = -1, 0, False
        return Topology(platoon_id=pid, z=z, size=carried.size, pattern=carried.pattern,
                        headway_s=carried.headway_s, joined=joined)

    # -- the policy's actions
    def veto(self, actions: NDArray[np.int8], ids: list[str], types: NDArray[np.int8],
             spacing: NDArray[np.float64], speed: NDArray[np.float64],
             length: NDArray[np.float64], min_gap: NDArray[np.float64],
             t: float) -> NDArray[np.int8]:
        """Decline the joins of held-off vehicles (until their gap opened) and of vehicles
        leaving first; release the hold-offs whose gap opened."""
        if not self.hold_off and not self.leaving:
            return actions
        row = self._rows(ids) if self.hold_off or self.leaving else {}
        out = actions.copy()
        for vid, since in list(self.hold_off.items()):
            k = row.get(vid)
            why = self._hold_off_ends(k, since, types, spacing, speed, length, min_gap, t)
            if why is None:
                out[k] = 0  # type: ignore[index]
                continue
            del self.hold_off[vid]
            if why == "opened":
                self.opened_without_emergency += 1
            elif why == "timed_out":
                self.timed_out += 1
        for vid, since in list(self.leaving.items()):
            k = row.get(vid)
            if k is None or t - since >= LEAVE_MAX_S:
                del self.leaving[vid]  # gone, or it did not change lane after all
            else:
                out[k] = 0
        return out

    def _rows(self, ids: list[str]) -> dict[str, int]:
        """Row of each id, kept while the caller passes the same list object (the
        controller reuses one list per road order, as the recorder relies on too)."""
        if ids is not self._rows_ids or len(ids) != len(self._rows_of):
            self._rows_ids, self._rows_of = ids, {v: k for k, v in enumerate(ids)}
        return self._rows_of

    def veto_due(self, ids: list[str], types: NDArray[np.int8], spacing: NDArray[np.float64],
                 speed: NDArray[np.float64], length: NDArray[np.float64],
                 min_gap: NDArray[np.float64], t: float) -> bool:
        """Whether ``veto`` would end a hold-off or a leave-first this round (the same
        tests, nothing changed).  While none ends, the vetoes are the last round's, so a
        round whose other inputs repeat may repeat its topology."""
        row = self._rows(ids) if self.hold_off or self.leaving else {}
        for vid, since in self.hold_off.items():
            if self._hold_off_ends(row.get(vid), since, types, spacing, speed, length, min_gap,
                                   t) is not None:
                return True
        return any(row.get(vid) is None or t - since >= LEAVE_MAX_S
                   for vid, since in self.leaving.items())

    def _hold_off_ends(self, k: int | None, since: float, types: NDArray[np.int8],
                       spacing: NDArray[np.float64], speed: NDArray[np.float64],
                       length: NDArray[np.float64], min_gap: NDArray[np.float64],
                       t: float) -> str | None:
        """Why the hold-off of row ``k`` ends this round ("gone": no longer behind anyone;
        "opened": its gap reached T_A v; "timed_out"), None: it goes on."""
        if k is None or k == 0:
            return "gone"
        own = int(_OWN[types[k]])
        T = float(self.headways[own]) if own >= 0 else 0.0
        gap = spacing[k] - length[k - 1] - min_gap[k]  # bumper gap net of s0 [m]
        if spacing[k] > 0 and gap >= T * speed[k]:
            return "opened"
        if t - since >= HOLD_OFF_MAX_S:
            return "timed_out"
        return None

    # -- a new topology
    def adopted(self, adapter: SumoAdapter, ids: list[str], lane: NDArray[np.int64],
                prev: Topology, topo: Topology, types: NDArray[np.int8]) -> None:
        """Count splits; set the lane-change modes of the option."""
        self._count_splits(ids, prev, topo)
        if self.option == LaneChange.FREE:
            return
        follower = (topo.z >= 2) & IS_CONNECTED[types]
        now = {ids[k] for k in np.flatnonzero(follower).tolist()} - self.leaving.keys()
        for vid in now - self.held_lc:
            adapter.set_lane_change_mode(vid, FOLLOWER_LC_MODE)
        for vid in self.held_lc - now:
            if vid in ids:
                adapter.set_lane_change_mode(vid, DEFAULT_LC_MODE)
        self.held_lc = now

    def wishes(self, adapter: SumoAdapter, ids: list[str], t: float) -> bool:
        """leave-first: held followers whose model wants to change lane leave their platoon
        (True: someone new leaves, the round must re-plan)."""
        if self.option != LaneChange.LEAVE_FIRST:
            return False
        new = False
        for vid in self.held_lc:
            if vid not in self.leaving and adapter.lane_change_wish(vid) != 0:
                self.leaving[vid] = t
                self.leave_first += 1
                new = True
        return new

    def _count_splits(self, ids: list[str], prev: Topology, topo: Topology) -> None:
        if len(prev.z) != len(ids):
            return
        if np.array_equal(prev.platoon_id, topo.platoon_id) and np.array_equal(
                prev.size, topo.size):
            return  # the same platoons
        members = np.flatnonzero((prev.platoon_id >= 0) & (prev.size >= 2))
        if not members.size:
            return
        n = len(ids)
        old = prev.platoon_id[members].astype(np.int64)
        new = np.where((topo.platoon_id[members] >= 0) & (topo.size[members] >= 2),
                       topo.platoon_id[members].astype(np.int64), -1 - members)
        pairs = np.unique(old * (2 * n + 2) + (new + n + 1))  # distinct (old, new) platoons
        _, n_new = np.unique(pairs // (2 * n + 2), return_counts=True)
        self.splits += int(np.count_nonzero(n_new > 1))

    # -- statistics
    def account(self, lane: NDArray[np.int64], topo: Topology,
                starts: NDArray[np.intp]) -> None:
        """One control round's per-lane platoon statistics (rows in lane blocks
        ``starts``)."""
        if not len(lane):
            return
        last = self._account_last
        if last is not None and last[0] is topo and last[1] is lane and last[2] is starts:
            rows = last[3]  # the same rounds' inputs: the same per-lane counts
        else:
            inp = topo.size >= 2
            nveh = np.diff(np.append(starts, len(lane)))
            npl = np.add.reduceat(inp.astype(np.int64), starts)
            nlead = np.add.reduceat((inp & (topo.z == 1)).astype(np.int64), starts)
            mx = np.maximum.reduceat(topo.size.astype(np.int64), starts)
            rows = list(zip(lane[starts].tolist(), nveh.tolist(), npl.tolist(), nlead.tolist(),
                            mx.tolist(), strict=True))
            self._account_last = (topo, lane, starts, rows)
        per = self.per_lane
        for key, nv, npl_j, nlead_j, mx_j in rows:
            st = per.get(key)
            if st is None:
                st = per[key] = LaneStats()
            st.rounds += 1
            st.vehicles += nv
            st.platooned += npl_j
            st.platoons += nlead_j
            if mx_j > st.max_size:
                st.max_size = mx_j
                self.max_per_lane_size = max(self.max_per_lane_size, st.max_size)

    def summary(self, control_interval_s: float) -> dict:
        dt = float(control_interval_s)
        lanes = {}
        for key in sorted(self.per_lane):
            st = self.per_lane[key]
            lanes[str(key)] = {
                "vehicle_s": round(st.vehicles * dt, 6),
                "platooned_vehicle_s": round(st.platooned * dt, 6),
                "platooned_share": round(st.platooned / st.vehicles, 6) if st.vehicles else 0.0,
                "mean_platoons": round(st.platoons / st.rounds, 6) if st.rounds else 0.0,
                "mean_platoon_size": (round(st.platooned / st.platoons, 6)
                                      if st.platoons else 0.0),
                "max_platoon_size": st.max_size,
            }
        return {"lane_change_option": self.option.value, "lane_changes": self.lane_changes,
                "ramp_merges": self.ramp_merges, "cut_ins": self.cut_ins,
                "platoon_splits": self.splits, "left_before_lane_change": self.leave_first,
                "hold_offs_opened": self.opened_without_emergency,
                "hold_offs_timed_out": self.timed_out,
                "max_platoon_size": self.max_per_lane_size, "per_lane": lanes}
