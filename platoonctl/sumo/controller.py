"""Platoon controller for a running SUMO simulation (SPEC §3-5 applied to measured traffic).

Every control interval: vehicles in lane order -> measured front-to-front distances ->
``build_topology`` (communication range on the measured distance) -> observations with the
training code (``platoonctl.core.observation``, built from the topology of the previous round)
-> policy actions for C rows -> patterns -> commands, only for vehicles whose pattern changed.

Dynamics:
- ``sumo``: SUMO's own IDM/ACC/CACC; a pattern change is a ``setType`` to the pattern's vType.
  A CAV in a CACC pattern gets caccCommunicationsOverrideMode 3 (CACC law even behind an H
  inside its platoon or behind a CHV, which SUMO would otherwise treat as a non-CACC leader).
  Headway *increases* are ramped with ``setTau`` at ``headway_ramp_s_per_s`` (a jump from 0.6 s
  to 1.4 s would make SUMO brake at 9 m/s^2 in one step); decreases apply at once.
- ``paper``: CAV and AV accelerations come from the Appendix B laws (``pattern_accel``: linear
  ACC k1, k2; CACC Taylor form kp, kd, dt) every simulation step, clipped to
  [-decel_max, accel_max], applied with ``setSpeed(v + a dt)`` under speed mode 0 (all SUMO
  checks off, so the simulated motion is exactly the law; collisions are reported, not
  prevented).  CHV and HV stay on SUMO's IDM, which is the paper's IDM.  The same headway ramp
  applies (to the T of the law).

The pure parts (``plan_commands``, ``paper_speeds``, ``LeaderProfile``) are functions of arrays;
``PlatoonController`` holds the per-vehicle state (struct of arrays) and talks to the adapter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.faults import FaultConfig
from platoonctl.core.models import ModelParams, pattern_accel
from platoonctl.core.observation import build_observations
from platoonctl.core.topology import Bridging, Topology, TopologyConfig, build_topology
from platoonctl.core.types import (
    IS_CONNECTED,
    NO_PATTERN,
    PATTERN_MODEL,
    PATTERN_NAMES,
    Model,
    VehicleType,
)
from platoonctl.errors import PolicyError, ScenarioError
from platoonctl.policy.base import Policy
from platoonctl.sumo.scenario import TYPE_PARAM, vtype_id

if TYPE_CHECKING:
    from platoonctl.sumo.adapter import SumoAdapter, VehicleState


class Dynamics(StrEnum):
    SUMO = "sumo"
    PAPER = "paper"


#: FCD-visible vehicle parameters (``--fcd-output.params``)
FCD_PARAMS = (TYPE_PARAM, "pattern", "platoon", "z")
#: speed mode for vehicles driven by the paper laws: 0 = no safe-speed, accel or decel checks
PAPER_SPEED_MODE = 0


@dataclass(frozen=True)
class LeaderProfile:
    """The paper's disturbance: steady v_ref, from start_s decelerate at decel for duration_s,
    then accelerate at the same rate back to v_ref."""

    v_ref: float = 20.0
    start_s: float = 600.0
    decel: float = 1.0
    duration_s: float = 3.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.v_ref) and self.v_ref > 0):
            raise ValueError(f"v_ref: must be > 0 m/s, got {self.v_ref!r}")
        if not (np.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"disturbance_start: must be >= 0 s, got {self.start_s!r}")
        if not (np.isfinite(self.decel) and self.decel >= 0):
            raise ValueError(f"disturbance_decel: must be >= 0 m/s^2, got {self.decel!r}")
        if not (np.isfinite(self.duration_s) and self.duration_s >= 0):
            raise ValueError(f"disturbance_duration: must be >= 0 s, got {self.duration_s!r}")
        if self.decel * self.duration_s >= self.v_ref:
            raise ValueError("disturbance: decel * duration must stay below v_ref (no stop)")

    @property
    def end_s(self) -> float:
        """End of the disturbance (leader back at v_ref) [s]."""
        return self.start_s + 2.0 * self.duration_s

    def speed(self, t: NDArray | float) -> NDArray | float:
        t = np.asarray(t, dtype=np.float64)
        dip = self.decel * self.duration_s
        u = t - self.start_s
        v = np.where(u <= 0, self.v_ref,
                     np.where(u <= self.duration_s, self.v_ref - self.decel * u,
                              np.minimum(self.v_ref, self.v_ref - dip
                                         + self.decel * (u - self.duration_s))))
        return v if v.ndim else float(v)


@dataclass(frozen=True)
class ControllerConfig:
    dynamics: Dynamics = Dynamics.SUMO
    control_interval_s: float = 0.1  # topology/policy period [s] (separate from the step)
    l_max: int | None = None
    comm_range_m: float = 300.0
    bridging: Bridging = Bridging.TABLE2
    headway_ramp_s_per_s: float = 0.05  # how fast a headway may grow [s of T per s]; 0 = jump
    accel_max: float = 1.0  # paper dynamics: acceleration bound [m/s^2] (the vTypes' accel)
    decel_max: float = 9.0  # paper dynamics: deceleration bound [m/s^2] (emergencyDecel)
    params: ModelParams = field(default_factory=ModelParams)
    # V2V/sensing faults (platoonctl.sumo.faults); None = no fault machinery at all,
    # FaultConfig() = no faults but the fault counters of the summary
    faults: FaultConfig | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dynamics", Dynamics(self.dynamics))
        object.__setattr__(self, "bridging", Bridging(self.bridging))
        if not (np.isfinite(self.control_interval_s) and self.control_interval_s > 0):
            raise ValueError(
                f"control_interval: must be > 0 s, got {self.control_interval_s!r}")
        if not (np.isfinite(self.headway_ramp_s_per_s) and self.headway_ramp_s_per_s >= 0):
            raise ValueError(
                f"headway_ramp: must be >= 0 s/s, got {self.headway_ramp_s_per_s!r}")
        for k in ("accel_max", "decel_max"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be > 0 m/s^2, got {v!r}")
        TopologyConfig(l_max=self.l_max, comm_range_m=self.comm_range_m)  # validates


# ------------------------------------------------------------------------------ pure logic


def spacing_front_to_front(pos: NDArray[np.float64]) -> NDArray[np.float64]:
    """Front-to-front distance of each vehicle to the one ahead (road order); [0] = 0."""
    sp = np.zeros_like(pos)
    sp[1:] = np.maximum(pos[:-1] - pos[1:], 0.0)
    return sp


def decide(
    types: NDArray[np.int8],
    prev: Topology,
    policy: Policy,
    topo_cfg: TopologyConfig,
    spacing_m: NDArray[np.float64],
    observable: NDArray[np.bool_] | None = None,
    obs: NDArray[np.float32] | None = None,
) -> Topology:
    """One control round: observations from the previous topology -> actions -> new topology.

    observable / obs: the fault hooks (``platoonctl.sumo.faults``): the integrity-rule join
    mask and the observations as the members see them (latency); None = ideal.
    """
    if obs is None:
        obs = build_observations(types, prev.z, prev.headway_s)
    c_rows = IS_CONNECTED[types]
    actions = np.zeros(len(types), dtype=np.int8)
    if c_rows.any():
        a = np.asarray(policy.act(obs[c_rows]))
        if a.shape != (int(c_rows.sum()),) or not np.isin(a, (0, 1)).all():
            raise PolicyError(
                f"policy {getattr(policy, 'name', policy)!r}: act() must return "
                f"{int(c_rows.sum())} actions in {{0, 1}}, got shape {a.shape}")
        actions[c_rows] = a
    return build_topology(types, actions, topo_cfg, spacing_m=spacing_m, observable=observable)


def paper_speeds(
    model: NDArray[np.int8],
    pos: NDArray[np.float64],
    speed: NDArray[np.float64],
    tau: NDArray[np.float64],
    dt: float,
    cfg: ControllerConfig,
    gap_err: NDArray[np.float64] | None = None,
    lead_speed: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Commanded speeds for the next step under the Appendix B laws (road order, [0] ignored).

    Returns (v_next, accel, n_clipped); semi-implicit Euler as SUMO integrates:
    v_{k+1} = v_k + a_k dt, x_{k+1} = x_k + v_{k+1} dt.
    Fault hooks (``platoonctl.sumo.faults``; None = exact): gap_err [m] added to each measured
    gap, lead_speed[k] = the leader speed row k's law sees (noisy / delayed) [m/s]."""
    n = len(pos)
    if n < 2:
        return speed.copy(), np.zeros(n), 0
    gap = np.empty(n)
    gap[0] = np.inf
    gap[1:] = pos[:-1] - pos[1:] - cfg.params.length_m  # bumper-to-bumper [m]
    if gap_err is not None:
        gap[1:] += gap_err[1:]
    dv = np.zeros(n)
    dv[1:] = (speed[:-1] if lead_speed is None else lead_speed[1:]) - speed[1:]
    acc = pattern_accel(model[1:], gap[1:], speed[1:], dv[1:], tau[1:], cfg.params)
    clipped = np.clip(acc, -cfg.decel_max, cfg.accel_max)
    n_clip = int(np.count_nonzero(clipped != acc))
    a = np.zeros(n)
    a[1:] = clipped
    return np.maximum(speed + a * dt, 0.0), a, n_clip


# ------------------------------------------------------------------------------ controller


class PlatoonController:
    """Stateful shell around the pure logic.  Call ``step(t)`` after every simulation step
    (or wrap it with ``adapter.ListenerAdapter``); ``update(t, state)`` when the caller
    already read the vehicle state this step (the run loop does, to read it only once)."""

    def __init__(self, adapter: SumoAdapter, policy: Policy, cfg: ControllerConfig,
                 leader: LeaderProfile | None = None) -> None:
        self.adapter = adapter
        self.policy = policy
        self.cfg = cfg
        self.leader_profile = leader
        self.topo_cfg = TopologyConfig(scheme=getattr(policy, "scheme", "ps2"), l_max=cfg.l_max,
                                       comm_range_m=cfg.comm_range_m, bridging=cfg.bridging)
        self._headways = cfg.params.headways()
        self._type_of: dict[str, int] = {}
        self._ids: list[str] = []  # road order of the last read
        self._next_control = 0.0
        self._ctrl_ms = round(cfg.control_interval_s * 1000)
        # per-vehicle state, keyed by id (vehicles may reorder after collisions)
        self._pattern: dict[str, int] = {}
        self._tau: dict[str, float] = {}
        self._target: dict[str, float] = {}
        self._platoon: dict[str, str] = {}
        self._z: dict[str, int] = {}
        self._paper_ids: set[str] = set()
        self.leader_id: str | None = None
        self.topology: Topology | None = None
        self.types: NDArray[np.int8] = np.zeros(0, dtype=np.int8)
        self.n_commands = 0
        self.n_clipped = 0
        self.n_rounds = 0
        self.faults = None  # FaultMonitor when cfg.faults is set
        if cfg.faults is not None:
            from platoonctl.sumo.faults import FaultMonitor

            self.faults = FaultMonitor(cfg.faults, cfg.control_interval_s, cfg.dynamics.value)

    # -- per vehicle type, read once
    def _types_for(self, ids: list[str]) -> NDArray[np.int8]:
        out = np.empty(len(ids), dtype=np.int8)
        for k, vid in enumerate(ids):
            code = self._type_of.get(vid)
            if code is None:
                name = self.adapter.vehicle_param(vid, TYPE_PARAM)
                try:
                    code = int(VehicleType[name.upper()])
                except KeyError:
                    raise ScenarioError(
                        f"vehicle {vid!r}: parameter {TYPE_PARAM!r} must be one of CAV, CHV, AV, "
                        f"HV, got {name!r} (write scenarios with tools/make_scenario.py)"
                    ) from None
                self._type_of[vid] = code
            out[k] = code
        return out

    def step(self, t: float) -> None:
        ids = list(self.adapter.vehicle_ids())
        state = self.adapter.read_state(ids, with_accel=False)
        self.update(t, state)

    def needs_state(self, t_ms: int) -> bool:
        """Does update() at this time need a fresh state read?"""
        return (self.cfg.dynamics == Dynamics.PAPER or self.topology is None
                or t_ms % self._ctrl_ms == 0)

    def update(self, t: float, state: VehicleState, dt: float | None = None) -> None:
        ids = state.ids
        if not ids:
            return
        if self.leader_id is None:
            self.leader_id = ids[0]
            self.adapter.set_parameter(self.leader_id, "pattern", "leader")
        t_ms = round(t * 1000)
        if self.topology is None or t_ms % self._ctrl_ms == 0:
            self._control(t, state)
        if self.cfg.dynamics == Dynamics.PAPER:
            self._paper_step(state, dt if dt is not None else self.adapter.step_length())

    # -- control round
    def _control(self, t: float, state: VehicleState) -> None:
        ids = state.ids
        if ids != self._ids:
            self.types = self._types_for(ids)
            self._ids = list(ids)
        types = self.types
        prev = self.topology
        if prev is None or len(prev.z) != len(ids):
            prev = build_topology(types, np.zeros(len(ids), dtype=np.int8), self.topo_cfg)
        if self.faults is None:
            topo = decide(types, prev, self.policy, self.topo_cfg,
                          spacing_front_to_front(state.pos))
        else:
            topo = self.faults.round(types, prev, self.policy, self.topo_cfg,
                                     spacing_front_to_front(state.pos), state.speed)
        self.topology = topo
        self.n_rounds += 1
        self._apply(ids, types, topo)
        self._ramp()

    def _apply(self, ids: list[str], types: NDArray[np.int8], topo: Topology) -> None:
        a = self.adapter
        ramp = self.cfg.headway_ramp_s_per_s > 0
        paper = self.cfg.dynamics == Dynamics.PAPER
        pid = topo.platoon_id
        for k in range(1, len(ids)):  # index 0 is the road's leader: scenario-driven
            vid = ids[k]
            if vid == self.leader_id:
                continue
            pat = int(topo.pattern[k])
            platoon = ids[pid[k]] if pid[k] >= 0 else ""
            if self._platoon.get(vid) != platoon:
                self._platoon[vid] = platoon
                a.set_parameter(vid, "platoon", platoon)
            zk = int(topo.z[k])
            if self._z.get(vid) != zk:
                self._z[vid] = zk
                a.set_parameter(vid, "z", str(zk))
            old = self._pattern.get(vid, NO_PATTERN)
            if pat == old or pat == NO_PATTERN:
                continue
            self._pattern[vid] = pat
            self.n_commands += 1
            target = float(self._headways[pat])
            # first command: the scenario inserted the vehicle loose (no platoons), so its
            # first pattern can only keep or tighten the headway - nothing to ramp
            cur = target if old == NO_PATTERN else self._tau[vid]
            a.set_type(vid, vtype_id(int(types[k]), pat))
            a.set_parameter(vid, "pattern", PATTERN_NAMES[pat])
            self._target[vid] = target
            if ramp and target > cur + 1e-9:
                self._tau[vid] = cur
                a.set_tau(vid, cur)
            else:
                self._tau[vid] = target
            if PATTERN_MODEL[pat] == Model.CACC:
                a.set_cacc_override(vid, 3)
            if paper and PATTERN_MODEL[pat] != Model.IDM and vid not in self._paper_ids:
                self._paper_ids.add(vid)
                a.set_speed_mode(vid, PAPER_SPEED_MODE)

    def _ramp(self) -> None:
        step = self.cfg.headway_ramp_s_per_s * self.cfg.control_interval_s
        if step <= 0:
            return
        a = self.adapter
        for vid, tau in list(self._tau.items()):
            target = self._target[vid]
            if tau >= target - 1e-12:
                continue
            new = min(target, tau + step)
            self._tau[vid] = new
            pat = self._pattern[vid]
            if new >= target - 1e-12:
                # back on the clean pattern vType (drops the private copy setTau made)
                a.set_type(vid, vtype_id(self._type_of[vid], pat))
            else:
                a.set_tau(vid, new)
            if PATTERN_MODEL[pat] == Model.CACC:
                a.set_cacc_override(vid, 3)

    # -- paper dynamics, every step
    def _paper_step(self, state: VehicleState, dt: float) -> None:
        ids = state.ids
        if ids != self._ids:
            return  # reordered since the last control round; the next round fixes it
        n = len(ids)
        model = np.full(n, Model.IDM, dtype=np.int8)
        tau = np.ones(n)
        for k, vid in enumerate(ids):
            pat = self._pattern.get(vid, NO_PATTERN)
            if pat >= 0 and vid in self._paper_ids:
                model[k] = PATTERN_MODEL[pat]
                tau[k] = self._tau[vid]
        mask = model != Model.IDM
        mask[0] = False
        if not mask.any():
            return
        if self.faults is not None and self.faults.perturbs_dynamics:
            gap_err, lead = self.faults.paper_inputs(state.speed, model)
            v_next, _acc, n_clip = paper_speeds(model, state.pos, state.speed, tau, dt, self.cfg,
                                                gap_err, lead)
        else:
            v_next, _acc, n_clip = paper_speeds(model, state.pos, state.speed, tau, dt, self.cfg)
        self.n_clipped += n_clip
        idx = np.flatnonzero(mask)
        self.adapter.set_speeds([ids[k] for k in idx], v_next[idx])
