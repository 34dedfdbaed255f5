"""Scripted lane changes of a scenario (``scenario.json`` ``"lane_changes"``): the cut-in.

A scenario may force a vehicle into another lane at a set time, e.g. a human driver into the
gap of a CAV platoon beside it (``sumo_scenarios/cut_in``)::

    "lane_changes": [{"time_s": 40, "vehicle": "hv", "lane": 0, "duration_s": 3}]

At ``time_s`` the vehicle gets lane-change mode ``FORCED_LC_MODE`` (no lane changes of its
own; a TraCI request is followed while avoiding immediate collisions only, so it takes a gap
a courteous driver would not) and ``changeLane(lane, duration_s)``: SUMO's lane index (0 =
rightmost) on the edge it drives.  Bad entries are a ``ScenarioError`` before the run
starts; a vehicle not on the road at that time is recorded as not done.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from platoonctl.errors import ScenarioError

if TYPE_CHECKING:
    from platoonctl.sumo.adapter import SumoAdapter

#: TraCI lane-change mode of a forced vehicle: bits 8-9 = 1 (avoid immediate collisions when
#: following a TraCI request), every own lane change off
FORCED_LC_MODE = 256


@dataclass(frozen=True)
class LaneChangeEvent:
    time_s: float
    vehicle: str
    lane: int
    duration_s: float = 3.0


def parse_events(meta: dict, where: str) -> tuple[LaneChangeEvent, ...]:
    """The scenario's scripted lane changes (none: empty); ScenarioError (one line) on a bad
    entry."""
    raw = meta.get("lane_changes", [])
    if not isinstance(raw, list):
        raise ScenarioError(f"{where}: lane_changes must be a list of "
                            "{time_s, vehicle, lane[, duration_s]}")
    out = []
    for k, e in enumerate(raw):
        try:
            ev = LaneChangeEvent(float(e["time_s"]), str(e["vehicle"]), int(e["lane"]),
                                 float(e.get("duration_s", 3.0)))
        except (KeyError, TypeError, ValueError):
            raise ScenarioError(f"{where}: lane_changes[{k}] needs time_s [s], vehicle (id) "
                                f"and lane (SUMO lane index), got {e!r}") from None
        if ev.time_s < 0 or ev.lane < 0 or ev.duration_s <= 0:
            raise ScenarioError(f"{where}: lane_changes[{k}]: time_s >= 0, lane >= 0 and "
                                f"duration_s > 0 needed, got {e!r}")
        out.append(ev)
    return tuple(sorted(out, key=lambda e: e.time_s))


@dataclass
class EventPlayer:
    """A run-loop listener (called with the simulated time after every step)."""

    adapter: SumoAdapter
    events: tuple[LaneChangeEvent, ...]
    done: list[dict] = field(default_factory=list)
    _next: int = 0

    def __call__(self, t: float) -> None:
        while self._next < len(self.events) and t >= self.events[self._next].time_s - 1e-9:
            ev = self.events[self._next]
            self._next += 1
            ok = ev.vehicle in self.adapter.vehicle_ids()
            if ok:
                self.adapter.set_lane_change_mode(ev.vehicle, FORCED_LC_MODE)
                self.adapter.change_lane(ev.vehicle, ev.lane, ev.duration_s)
            self.done.append({"time_s": ev.time_s, "vehicle": ev.vehicle, "lane": ev.lane,
                              "done": ok, "at_s": round(t, 6)})
