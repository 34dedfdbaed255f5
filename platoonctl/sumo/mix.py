"""The traffic mix and operating speed a user's scenario implies (``--mix-from SCENARIO``).

Pure XML (no libsumo): the scenario's demand typed as ``run`` types it (a vehicle's own
``platoonctl.type`` param, its vType's, ``--type-map``, ``--unmapped``), counted with flows by
their expected number (``calibrate.demand_counts``), gives the shares of CAV, CHV, AV and HV.
The operating speed v_e: on one single-lane road nobody overtakes, so the stream moves at the
speed of its slowest vType on each edge (min of its maxSpeed and the edge's limit x its
speedFactor); v_e is that speed averaged over the road's edges by their length.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoonctl.core.types import TYPE_NAMES, VehicleType
from platoonctl.errors import ScenarioError

#: SUMO's default maxSpeed by vClass [m/s] where a vType does not give one
_VCLASS_MAX = {"truck": 36.11, "trailer": 36.11, "bus": 27.78, "coach": 27.78,
               "moped": 12.5, "bicycle": 5.56, "tram": 22.22, "rail_urban": 27.78}
_PASSENGER_MAX = 55.56


@dataclass(frozen=True)
class ScenarioMix:
    shares: tuple[float, float, float, float]  # CAV, CHV, AV, HV
    v_e: float  # [m/s]
    slowest: dict[str, str]  # edge -> the vType that sets its speed
    text: str  # what the output states

    @property
    def mix_option(self) -> str:
        """The shares as ``--mix`` takes them (rounded to 4 places, summing to 1)."""
        s = np.round(np.asarray(self.shares), 4)
        s[int(np.argmax(s))] += round(1.0 - float(s.sum()), 4)
        return ",".join(f"{x:g}" for x in s)


def scenario_mix(path: str | Path, type_map: str | None = None, unmapped: str = "error"
                 ) -> ScenarioMix:
    from platoonctl.resources import scenario_arg
    from platoonctl.sumo.calibrate import demand_counts
    from platoonctl.sumo.inputs import read_scenario
    from platoonctl.sumo.scenario import LEADER_VTYPE

    sc = read_scenario(scenario_arg(str(path)))
    counts = demand_counts(sc, type_map, unmapped)
    if sc.meta and LEADER_VTYPE in sc.vtypes:  # platoonctl's generated scenarios: the leader
        counts = {k: v for k, v in counts.items() if k[0] != LEADER_VTYPE} or counts
    total = sum(counts.values())
    if total <= 0:
        raise ScenarioError(f"--mix-from {path}: its demand holds no typed vehicle")
    shares = tuple(sum(n for (_, t), n in counts.items() if t == k) / total
                   for k in VehicleType)
    vts = sorted({vt for vt, _ in counts})
    slowest, speeds, lengths = {}, [], []
    for e in sc.road.edges:
        limit = sc.road.speeds.get(e)
        if limit is None:
            continue

        def top(vt: str, limit: float = limit) -> float:
            v = sc.vtypes[vt]
            vmax = v.num("maxSpeed", _VCLASS_MAX.get(v.attrs.get("vClass", ""),
                                                     _PASSENGER_MAX))
            return min(vmax, limit * v.num("speedFactor", 1.0))

        vt = min(vts, key=top)
        slowest[e] = vt
        speeds.append(top(vt))
        lengths.append(sc.road.offsets.get(e, 0.0))
    if not speeds:
        raise ScenarioError(f"--mix-from {path}: no speed limit found on its road")
    ends = [*lengths[1:], sc.road.length_m]
    w = np.maximum(np.asarray(ends) - np.asarray(lengths), 1e-9)
    v_e = float(np.round(np.average(speeds, weights=w), 2))
    n = {TYPE_NAMES[k]: sum(c for (_, t), c in counts.items() if t == k) for k in VehicleType}
    text = (f"mix from {sc.cfg.name}: " + ", ".join(f"{k} {s:.3f}" for k, s in
                                                    zip(n, shares, strict=True))
            + f" ({total:g} vehicles: " + ", ".join(f"{k} {v:g}" for k, v in n.items())
            + f"); v_e {v_e:g} m/s (the speed of the slowest vType on each edge, "
            + ", ".join(f"{e} {slowest[e]}" for e in slowest) + ", averaged by length)")
    return ScenarioMix(shares, v_e, slowest, text)
