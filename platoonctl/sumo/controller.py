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
from platoonctl.core.models import ModelParams, acc_accel, cacc_accel, pattern_accel
from platoonctl.core.observation import build_observations, obs_context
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

    def speed_at(self, t: float) -> float:
        """Scalar profile (the run loop calls this every step)."""
        u = t - self.start_s
        if u <= 0:
            return self.v_ref
        if u <= self.duration_s:
            return self.v_ref - self.decel * u
        return min(self.v_ref, self.v_ref - self.decel * self.duration_s
                   + self.decel * (u - self.duration_s))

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
    v_ref: float | None = None,
) -> Topology:
    """One control round: observations from the previous topology -> actions -> new topology.

    observable / obs: the fault hooks (``platoonctl.sumo.faults``): the integrity-rule join
    mask and the observations as the members see them (latency); None = ideal.
    """
    if obs is None:  # v_ref: the run's operating speed (observation version 2 policies)
        obs = build_observations(types, prev.z, prev.headway_s,
                                 **obs_context(policy, v_ref, spacing_m, topo_cfg.comm_range_m))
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
    idx: NDArray[np.intp] | None = None,
    gap_err: NDArray[np.float64] | None = None,
    lead_speed: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Commanded next-step speeds of the vehicles ``idx`` (road positions >= 1; default all
    but the first) under the Appendix B laws of their ``model``.

    Returns (v_next, accel, n_clipped) for ``idx``; semi-implicit Euler as SUMO integrates:
    v_{k+1} = v_k + a_k dt, x_{k+1} = x_k + v_{k+1} dt.
    Fault hooks (``platoonctl.sumo.faults``; None = exact), arrays over all road positions:
    gap_err [m] added to each measured gap, lead_speed[k] = the leader speed row k's law sees
    (noisy / delayed) [m/s]."""
    if idx is None:
        idx = np.arange(1, len(pos))
    if idx.size == 0:
        return np.zeros(0), np.zeros(0), 0
    ahead = idx - 1
    gap = pos[ahead] - pos[idx] - cfg.params.length_m  # bumper-to-bumper [m]
    if gap_err is not None:
        gap = gap + gap_err[idx]
    v = speed[idx]
    m = model[idx]
    dv = (speed[ahead] if lead_speed is None else lead_speed[idx]) - v
    T = tau[idx]
    if (m == Model.IDM).any():  # general path (the controller never sends IDM vehicles here)
        acc = pattern_accel(m, gap, v, dv, T, cfg.params)
    else:  # the same core laws without pattern_accel's masking: this runs every step
        net = gap - cfg.params.s0
        acc = np.where(m == Model.ACC, acc_accel(net, v, dv, T, cfg.params.acc),
                       cacc_accel(net, v, dv, T, cfg.params.cacc))
    clipped = np.clip(acc, -cfg.decel_max, cfg.accel_max)
    n_clip = int(np.count_nonzero(clipped != acc))
    return np.maximum(v + clipped * dt, 0.0), clipped, n_clip


# ------------------------------------------------------------------------------ controller


def _same(a: list[str], b: list[str]) -> bool:
    return a is b or a == b


class PlatoonController:
    """Stateful shell around the pure logic.  Call ``step(t)`` after every simulation step
    (or wrap it with ``adapter.ListenerAdapter``); ``update(t, state)`` when the caller
    already read the vehicle state this step (the run loop does, to read it only once).

    Per-vehicle state is a struct of arrays aligned with the road order of the last control
    round (re-permuted in the rare case the order changes).  A round whose inputs are the same
    as the last one's (same topology, same range checks) is skipped: the policy is a
    deterministic function of the observations, so it would decide the same.
    """

    def __init__(self, adapter: SumoAdapter, policy: Policy, cfg: ControllerConfig,
                 leader: LeaderProfile | None = None) -> None:
        self.adapter = adapter
        self.policy = policy
        self.cfg = cfg
        self.leader_profile = leader
        self.topo_cfg = TopologyConfig(scheme=getattr(policy, "scheme", "ps2"), l_max=cfg.l_max,
                                       comm_range_m=cfg.comm_range_m, bridging=cfg.bridging)
        self._headways = cfg.params.headways()
        # a policy may declare deterministic = False (e.g. time-varying): never skip its rounds
        self._cacheable = bool(getattr(policy, "deterministic", True))
        self._paper = cfg.dynamics == Dynamics.PAPER
        self._ctrl_ms = round(cfg.control_interval_s * 1000)
        self._type_of: dict[str, int] = {}
        self._ids: list[str] = []
        self.types = np.zeros(0, dtype=np.int8)
        self._pattern = np.zeros(0, dtype=np.int8)
        self._tau = np.zeros(0)
        self._target = np.zeros(0)
        self._pid = np.zeros(0, dtype=np.int32)
        self._z = np.zeros(0, dtype=np.int32)
        self._is_paper = np.zeros(0, dtype=bool)
        self._ctv = np.zeros(0, dtype=np.int64)
        self._has_ctv = np.zeros(0, dtype=bool)
        self._in_range: NDArray[np.bool_] | None = None
        self._stable = False
        self._paper_cache: tuple[NDArray, NDArray, list[str]] | None = None
        self.leader_id: str | None = None
        self.topology: Topology | None = None
        self.n_commands = 0
        self.n_clipped = 0
        self.n_rounds = 0
        self.n_decisions = 0
        self.faults = None  # FaultMonitor when cfg.faults is set
        # fresh fault draws every round: no round may be skipped as "same inputs"
        self._may_skip = cfg.faults is None or not cfg.faults.enabled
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

    def _reorder(self, ids: list[str]) -> None:
        """New road order (first call, arrivals, overlap after a collision): permute state."""
        old = {v: k for k, v in enumerate(self._ids)}
        src = np.array([old.get(v, -1) for v in ids], dtype=np.int64)
        have = src >= 0

        def perm(arr: NDArray, fill: float) -> NDArray:
            out = np.full(len(ids), fill, dtype=arr.dtype)
            out[have] = arr[src[have]]
            return out

        self._pattern = perm(self._pattern, NO_PATTERN)
        self._tau = perm(self._tau, 0.0)
        self._target = perm(self._target, 0.0)
        self._pid = perm(self._pid, -2)  # -2: never told, so the first round sets the param
        self._z = perm(self._z, -1)
        self._is_paper = perm(self._is_paper, False)
        self._ids = ids  # the caller's list: an identity check is enough while it is reused
        self.types = self._types_for(self._ids)
        pos_idx = np.arange(len(ids))
        is_c = IS_CONNECTED[self.types]
        last_c = np.maximum.accumulate(np.where(is_c, pos_idx, -1))
        self._ctv = np.full(len(ids), -1, dtype=np.int64)
        self._ctv[1:] = last_c[:-1]
        self._has_ctv = is_c & (self._ctv >= 0)
        self._in_range = None
        self._stable = False
        self.topology = None
        self._paper_cache = None

    def step(self, t: float) -> None:
        ids = list(self.adapter.vehicle_ids())
        state = self.adapter.read_state(ids, with_accel=False)
        self.update(t, state)

    def needs_state(self, t_ms: int) -> bool:
        """Does update() at this time need a fresh state read?"""
        return self._paper or self.topology is None or t_ms % self._ctrl_ms == 0

    def update(self, t: float, state: VehicleState, dt: float | None = None) -> None:
        ids = state.ids
        if not ids:
            return
        if self.leader_id is None:
            self.leader_id = ids[0]
            self.adapter.set_parameter(self.leader_id, "pattern", "leader")
        if self.topology is None or round(t * 1000) % self._ctrl_ms == 0 or not _same(ids, self._ids):
            self._control(state)
        if self._paper:
            self._paper_step(state, dt if dt is not None else self.adapter.step_length())

    # -- control round
    def _control(self, state: VehicleState) -> None:
        ids = state.ids
        if not _same(ids, self._ids):
            self._reorder(ids)
        self.n_rounds += 1
        pos = state.pos
        in_range = self._has_ctv & (pos[np.maximum(self._ctv, 0)] - pos < self.cfg.comm_range_m)
        if (self._stable and self._cacheable and self._in_range is not None
                and np.array_equal(in_range, self._in_range)):
            if self.faults is not None:
                self.faults.repeat()  # same topology as the last round: count it again
            self._ramp()
            return
        prev = self.topology
        if prev is None:
            prev = build_topology(self.types, np.zeros(len(ids), dtype=np.int8), self.topo_cfg)
        v_ref = (self.leader_profile.v_ref if self.leader_profile is not None
                 else float(np.mean(state.speed)))  # v_e of observation-version-2 policies
        if self.faults is None:
            topo = decide(self.types, prev, self.policy, self.topo_cfg,
                          spacing_front_to_front(pos), v_ref=v_ref)
        else:
            topo = self.faults.round(self.types, prev, self.policy, self.topo_cfg,
                                     spacing_front_to_front(pos), state.speed, v_ref=v_ref)
        self.n_decisions += 1
        self._stable = (self._may_skip and self.topology is not None
                        and np.array_equal(topo.z, prev.z)
                        and np.array_equal(topo.pattern, prev.pattern)
                        and np.array_equal(topo.platoon_id, prev.platoon_id))
        self._in_range = in_range
        self.topology = topo
        self._apply(ids, topo)
        self._ramp()

    def _apply(self, ids: list[str], topo: Topology) -> None:
        a = self.adapter
        lead = np.array([v == self.leader_id for v in ids]) if ids[0] != self.leader_id \
            else np.arange(len(ids)) == 0
        pid = topo.platoon_id
        for k in np.flatnonzero((pid != self._pid) & ~lead).tolist():
            a.set_parameter(ids[k], "platoon", ids[pid[k]] if pid[k] >= 0 else "")
        self._pid = pid.copy()
        for k in np.flatnonzero((topo.z != self._z) & ~lead).tolist():
            a.set_parameter(ids[k], "z", str(int(topo.z[k])))
        self._z = topo.z.copy()
        new = topo.pattern
        changed = (new != self._pattern) & (new != NO_PATTERN) & ~lead
        if not changed.any():
            return
        ramp = self.cfg.headway_ramp_s_per_s > 0
        for k in np.flatnonzero(changed).tolist():
            vid = ids[k]
            pat = int(new[k])
            old = int(self._pattern[k])
            self.n_commands += 1
            target = float(self._headways[pat])
            # first command: the scenario inserted the vehicle loose (no platoons), so its
            # first pattern can only keep or tighten the headway - nothing to ramp
            cur = target if old == NO_PATTERN else float(self._tau[k])
            a.set_type(vid, vtype_id(int(self.types[k]), pat))
            a.set_parameter(vid, "pattern", PATTERN_NAMES[pat])
            if ramp and target > cur + 1e-9:
                a.set_tau(vid, cur)
            else:
                cur = target
            self._pattern[k] = pat
            self._tau[k] = cur
            self._target[k] = target
            if PATTERN_MODEL[pat] == Model.CACC:
                a.set_cacc_override(vid, 3)
            if self._paper and PATTERN_MODEL[pat] != Model.IDM and not self._is_paper[k]:
                self._is_paper[k] = True
                a.set_speed_mode(vid, PAPER_SPEED_MODE)
        self._paper_cache = None

    def _ramp(self) -> None:
        inc = self.cfg.headway_ramp_s_per_s * self.cfg.control_interval_s
        if inc <= 0:
            return
        idx = np.flatnonzero(self._tau < self._target - 1e-12)
        if idx.size == 0:
            return
        a = self.adapter
        for k in idx.tolist():
            vid = self._ids[k]
            new = min(float(self._target[k]), float(self._tau[k]) + inc)
            self._tau[k] = new
            pat = int(self._pattern[k])
            if new >= self._target[k] - 1e-12:
                # back on the clean pattern vType (drops the private copy setTau made)
                a.set_type(vid, vtype_id(int(self.types[k]), pat))
            else:
                a.set_tau(vid, new)
            if PATTERN_MODEL[pat] == Model.CACC:
                a.set_cacc_override(vid, 3)

    # -- paper dynamics, every step
    def _paper_step(self, state: VehicleState, dt: float) -> None:
        ids = state.ids
        if not _same(ids, self._ids):
            return  # reordered since the last control round; the next round fixes it
        if self._paper_cache is None:
            model = np.where(self._is_paper & (self._pattern >= 0),
                             PATTERN_MODEL[np.maximum(self._pattern, 0)], Model.IDM
                             ).astype(np.int8)
            if self.leader_id in ids:
                model[ids.index(self.leader_id)] = Model.IDM
            model[0] = Model.IDM
            idx = np.flatnonzero(model != Model.IDM)
            self._paper_cache = (model, idx, [ids[k] for k in idx.tolist()])
        model, idx, pids = self._paper_cache
        if idx.size == 0:
            return
        if self.faults is not None and self.faults.perturbs_dynamics:
            gap_err, lead = self.faults.paper_inputs(state.speed, model)
            v_next, _acc, n_clip = paper_speeds(model, state.pos, state.speed, self._tau, dt,
                                                self.cfg, idx, gap_err, lead)
        else:
            v_next, _acc, n_clip = paper_speeds(model, state.pos, state.speed, self._tau, dt,
                                                self.cfg, idx)
        self.n_clipped += n_clip
        self.adapter.set_speeds(pids, v_next)
