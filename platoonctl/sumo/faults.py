"""The SUMO layer's faults: per-interval fault draws for the controller of a SUMO run, and the
summary counters.

With a ``FaultConfig`` the controller's round goes through the monitor:

- no faults (``FaultConfig()``): the fault-free round (no random draws, bit for bit the
  fault-free result), plus counting the time C vehicles spend demoted (``count_ideal``);
- with faults (``seen``, then the policy, then ``topology``): the interval's draws (``platoonctl.core.faults``) -> the observations as the
  members see them (latency) -> the policy -> the topology under the integrity rule (and the
  noisy distances), and for the counters the topology the *same actions* give without faults.

Counters (``summary()``; vehicle-intervals are converted to vehicle-seconds):

- ``links_lost``: C vehicle-intervals whose message from its CTV was lost;
- ``relays_lost``: C vehicle-intervals with a bridged H whose state no adjacent CAV relayed;
- ``blocked_joins``: joins the fault-free topology had and the faulty one did not;
- ``dissolutions``: of those, links of a platoon that existed in the previous interval (a live
  platoon split by a fault; it re-forms by the normal join rules when the fault clears);
- ``demoted_vehicle_s``: time C vehicles spent in their demoted patterns (CAV in A, CHV in H);
- ``fault_fallback_vehicle_s``: time vehicles spent in a pattern other than the fault-free one.

Under the ``paper`` dynamics the faults also reach the ACC/CACC laws (``perturbs_dynamics``):
gap noise on every law, speed noise on the leader speed each law sees, and the latency on the
leader speed of CACC laws (V2V).  SUMO's native models cannot be fed perturbed inputs, so under
the ``sumo`` dynamics faults act through the topology and observations only.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.faults import (
    FaultConfig,
    FaultDraw,
    FaultProcess,
    ctv_index,
    noisy_spacing,
    observable_mask,
)
from platoonctl.core.topology import Topology, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED, Model, Pattern
from platoonctl.policy.base import Policy
from platoonctl.sumo.decision import observe

#: demoted pattern of each vehicle type (SPEC §4: CAV -> A (ACC), CHV -> H); -2 = none (no
#: pattern, NO_PATTERN = -1 included, ever equals it)
_DEMOTED = np.array([Pattern.A, Pattern.H, -2, -2], dtype=np.int8)

COUNTERS = ("rounds", "links_lost", "relays_lost", "blocked_joins", "dissolutions")


class FaultMonitor:
    def __init__(self, cfg: FaultConfig, control_interval_s: float, dynamics: str = "sumo"):
        self.cfg = cfg
        self.dt = float(control_interval_s)
        self.proc = FaultProcess(cfg) if cfg.enabled else None
        self.counts = dict.fromkeys(COUNTERS, 0)
        self._demoted = 0  # vehicle-intervals
        self._fallback = 0
        self.perturbs_dynamics = bool(
            dynamics == "paper" and cfg.enabled and (cfg.noisy or cfg.v2v_latency > 0))
        self._speeds: deque[NDArray[np.float64]] = deque(maxlen=cfg.v2v_latency + 1)
        self._dem_types: NDArray[np.int8] | None = None  # the types _dem was made for
        self._dem = _DEMOTED[:0]
        self._last_demoted = 0

    def repeat(self) -> None:
        """A round the controller skipped (same inputs, no faults): same topology again."""
        self.counts["rounds"] += 1
        self._demoted += self._last_demoted

    def _n_demoted(self, types: NDArray[np.int8], pattern: NDArray[np.int8]) -> int:
        # the controller keeps one types array until the vehicle set changes: cache per array
        if types is not self._dem_types:
            self._dem_types, self._dem = types, _DEMOTED[types]
        self._last_demoted = int(np.count_nonzero(pattern == self._dem))
        return self._last_demoted

    def count_ideal(self, types: NDArray[np.int8], topo: Topology) -> None:
        """A round without faults (no draws) that formed ``topo``: counted as ``round`` does."""
        self.counts["rounds"] += 1
        self._demoted += self._n_demoted(types, topo.pattern)

    # -- one control interval with faults (the controller asks the policy in between)
    def seen(self, types: NDArray[np.int8], prev: Topology, policy: Policy,
             topo_cfg: TopologyConfig, spacing_m: NDArray[np.float64],
             v_e: float | None = None) -> tuple[NDArray[np.float32], FaultDraw]:
        """The interval's fault draws and the observations as the members see them
        (latency); the controller gives them to the policy (``decision.join_actions``) and
        the actions to ``topology``."""
        assert self.proc is not None, "seen(): a monitor without faults has no draws"
        self.counts["rounds"] += 1
        draw = self.proc.draw((1, len(types)))
        obs = self.proc.observe(observe(types, prev, policy, spacing_m, topo_cfg.comm_range_m,
                                        v_e))
        return obs, draw

    def topology(self, types: NDArray[np.int8], prev: Topology, actions: NDArray[np.int8],
                 topo_cfg: TopologyConfig, spacing_m: NDArray[np.float64], draw: FaultDraw,
                 speed: NDArray[np.float64] | None = None) -> Topology:
        """The topology of the policy's ``actions`` under the integrity rule and the noisy
        distances of ``draw``; counted against the topology the same actions give without
        faults."""
        ob = draw.observable(types[None])
        topo = build_topology(types, actions, topo_cfg,
                              spacing_m=noisy_spacing(spacing_m, draw.spacing_err_m),
                              observable=None if ob is None else ob[0])
        ref = build_topology(types, actions, topo_cfg, spacing_m=spacing_m)
        self._count(types, prev, topo, ref, draw)
        if self.perturbs_dynamics and self.cfg.v2v_latency > 0 and speed is not None:
            if self._speeds and self._speeds[0].shape != speed.shape:
                self._speeds.clear()
            self._speeds.append(np.array(speed, dtype=np.float64))
        return topo

    def _count(self, types, prev: Topology, topo: Topology, ref: Topology, draw) -> None:
        cnt = self.counts
        c = IS_CONNECTED[types]
        has = c & (ctv_index(types[None])[0] >= 0)
        if draw.link_ok is not None:
            cnt["links_lost"] += int(np.count_nonzero(has & ~draw.link_ok[0]))
        if draw.sensor_ok is not None:
            relay = observable_mask(types[None], None, draw.sensor_ok)  # relays on their own
            cnt["relays_lost"] += int(np.count_nonzero(has & ~relay[0]))
        blocked = ref.joined & ~topo.joined
        cnt["blocked_joins"] += int(np.count_nonzero(blocked))
        if len(prev.joined) == len(types):
            cnt["dissolutions"] += int(np.count_nonzero(blocked & prev.joined))
        self._demoted += self._n_demoted(types, topo.pattern)
        self._fallback += int(np.count_nonzero(topo.pattern != ref.pattern))

    # -- paper dynamics, every simulation step
    def paper_inputs(self, speed: NDArray[np.float64], model: NDArray[np.int8]
                     ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64]]:
        """(gap error [m] or None, leader speed each row's law sees [m/s]) for this step."""
        cfg, rng = self.cfg, self.proc.rng
        n = len(speed)
        lead = np.empty(n)
        lead[0] = speed[0]
        lead[1:] = speed[:-1]
        if cfg.v2v_latency > 0 and self._speeds and self._speeds[0].shape == speed.shape:
            old = self._speeds[0]
            cacc = np.zeros(n, dtype=bool)
            cacc[1:] = model[1:] == Model.CACC
            lead[1:] = np.where(cacc[1:], old[:-1], lead[1:])
        gap_err = rng.normal(0.0, cfg.obs_noise_m, n) if cfg.obs_noise_m > 0 else None
        if cfg.obs_noise_mps > 0:
            lead = lead + rng.normal(0.0, cfg.obs_noise_mps, n)
        return gap_err, lead

    # -- summary.json
    def summary(self) -> dict:
        c = self.counts
        return {
            "enabled": self.cfg.enabled,
            "config": self.cfg.to_dict(),
            "mean_loss": self.cfg.mean_loss,
            **{k: int(v) for k, v in c.items()},
            "demoted_vehicle_s": round(self._demoted * self.dt, 6),
            "fault_fallback_vehicle_s": round(self._fallback * self.dt, 6),
        }
