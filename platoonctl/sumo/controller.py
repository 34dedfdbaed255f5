"""Platoon controller for a running SUMO simulation (SPEC §3-5 applied to measured traffic).

Every control interval: vehicles in lane order -> measured front-to-front distances ->
``build_topology`` (communication range on the measured distance) -> observations with the
training code (``platoonctl.core.observation``, built from the topology of the previous round)
-> policy actions for C rows -> patterns -> commands, only for vehicles whose pattern changed.

Dynamics:
Vehicle types come from the ``Catalog`` (``platoonctl.sumo.vtypes``): the type of a new vehicle
is resolved once, when it first appears (vehicle param, vType param, --type-map, --unmapped).
AV and HV vehicles are never switched (they keep the user's vType); the disturbance vehicle
(``leader_id``, set by the run loop) is never commanded.

- ``sumo``: SUMO's own IDM/ACC/CACC; a pattern change is a ``setType`` to the pattern vType
  derived from the vehicle's own vType (``<vType>.<PATTERN>``).
  A CAV in a CACC pattern gets caccCommunicationsOverrideMode 3 (CACC law even behind an H
  inside its platoon or behind a CHV, which SUMO would otherwise treat as a non-CACC leader).
  Headway *increases* are ramped with ``setTau`` at ``headway_ramp_s_per_s`` (a jump from 0.6 s
  to 1.4 s would make SUMO brake at 9 m/s^2 in one step); decreases apply at once.
- ``paper``: CAV and AV accelerations come from the Appendix B laws (``core.paper_laws``: linear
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
from platoonctl.core.lane_order import lane_ctv, lane_spacing, lane_topology, spacing_front_to_front
from platoonctl.core.models import ModelParams
from platoonctl.core.observation import mix_windows, type_csum
from platoonctl.core.paper_laws import PaperLimits, PaperRows, paper_speeds, safe_speed
from platoonctl.core.speeds import V_E_DEFAULT_MS, OperatingSpeed, SpeedState
from platoonctl.core.topology import Bridging, Topology, TopologyConfig, build_topology
from platoonctl.core.types import (
    IS_CONNECTED,
    NO_PATTERN,
    PATTERN_MODEL,
    PATTERN_NAMES,
    TYPE_NAMES,
    Model,
    VehicleType,
)
from platoonctl.errors import PolicyError
from platoonctl.policy.base import ConstantPolicy, Policy, as_policy, is_oracle, v_e_grid
from platoonctl.sumo.decision import decide, join_actions, observe, observe_again, told_v_e
from platoonctl.sumo.inputs import TYPE_PARAM
from platoonctl.sumo.lanes import LaneChange, LaneMonitor
from platoonctl.sumo.vtypes import TYPE_PATTERNS, Catalog, derived_id, template_id

#: ``paper_speeds``, ``PaperLimits`` and ``safe_speed`` live in ``core.paper_laws`` (re-exported)
__all__ = ["decide", "PlatoonController", "ControllerConfig", "Dynamics", "LeaderProfile",
           "Fleet", "PaperLimits", "paper_speeds", "safe_speed", "spacing_front_to_front",
           "FCD_PARAMS"]

if TYPE_CHECKING:
    from platoonctl.sumo.adapter import SumoAdapter, VehicleState, VTypeLimits


class Dynamics(StrEnum):
    SUMO = "sumo"
    PAPER = "paper"


#: FCD-visible vehicle parameters (``--fcd-output.params``)
FCD_PARAMS = (TYPE_PARAM, "pattern", "platoon", "z")
#: speed mode for vehicles driven by the paper laws: 0 = no safe-speed, accel or decel checks
PAPER_SPEED_MODE = 0
#: SUMO's default speed mode (all checks on)
DEFAULT_SPEED_MODE = 31
#: bound on how fast the distance between a vehicle and its CTV can change [m/s]: a range
#: check m metres from the range is re-done after m / (V_REL_MAX_MPS * interval) rounds only
V_REL_MAX_MPS = 70.0
#: oracle solves kept per road order (keyed by range checks and v_e; cleared on a reorder):
#: a bound on memory only, a road order sees a handful of distinct inputs
ORACLE_CACHE_SIZE = 256


@dataclass(frozen=True)
class LeaderProfile:
    """The paper's disturbance: steady v_start (the vehicle's speed when the dip starts), from
    start_s decelerate at decel for duration_s, then accelerate at the same rate back to
    v_start."""

    v_start: float = V_E_DEFAULT_MS  # the paper's leader: steady at v_e
    start_s: float = 600.0
    decel: float = 1.0
    duration_s: float = 3.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.v_start) and self.v_start > 0):
            raise ValueError(f"v_start (alias v_ref): must be > 0 m/s, got {self.v_start!r}")
        if not (np.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"disturbance_start: must be >= 0 s, got {self.start_s!r}")
        if not (np.isfinite(self.decel) and self.decel >= 0):
            raise ValueError(f"disturbance_decel: must be >= 0 m/s^2, got {self.decel!r}")
        if not (np.isfinite(self.duration_s) and self.duration_s >= 0):
            raise ValueError(f"disturbance_duration: must be >= 0 s, got {self.duration_s!r}")
        if self.decel * self.duration_s >= self.v_start:
            raise ValueError("disturbance: decel * duration must stay below the start speed (no stop)")

    @property
    def end_s(self) -> float:
        """End of the disturbance (leader back at v_start) [s]."""
        return self.start_s + 2.0 * self.duration_s

    def speed_at(self, t: float) -> float:
        """Scalar profile (the run loop calls this every step)."""
        u = t - self.start_s
        if u <= 0:
            return self.v_start
        if u <= self.duration_s:
            return self.v_start - self.decel * u
        return min(self.v_start, self.v_start - self.decel * self.duration_s
                   + self.decel * (u - self.duration_s))


@dataclass(frozen=True)
class ControllerConfig:
    dynamics: Dynamics = Dynamics.SUMO
    control_interval_s: float = 0.1  # topology/policy period [s] (separate from the step)
    l_max: int | None = None
    comm_range_m: float = 300.0
    bridging: Bridging = Bridging.TABLE2
    headway_ramp_s_per_s: float = 0.05  # how fast a headway may grow [s of T per s]; 0 = jump
    # paper_speeds without per-vehicle limits only (the controller uses each vehicle's
    # vType accel / emergencyDecel / maxSpeed): the SPEC's fixed clip [m/s^2]
    accel_max: float = 1.0
    decel_max: float = 9.0
    params: ModelParams = field(default_factory=ModelParams)
    # V2V/sensing faults (platoonctl.sumo.faults); None = no fault machinery at all,
    # FaultConfig() = no faults but the fault counters of the summary
    faults: FaultConfig | None = None
    #: multi-lane roads: what platoon members may do (``sumo.lanes.LaneChange``)
    lane_change: LaneChange = LaneChange.FREE

    def __post_init__(self) -> None:
        object.__setattr__(self, "dynamics", Dynamics(self.dynamics))
        object.__setattr__(self, "lane_change", LaneChange(self.lane_change))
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


def check_policy(policy: Policy, cfg: ControllerConfig) -> None:
    """A policy the controller cannot host with these settings: PolicyError (one line).

    The oracle is a centralised reference with perfect knowledge of the sequence: V2V or
    sensing faults (what the members cannot see) have no meaning for it."""
    if is_oracle(policy) and cfg.faults is not None and cfg.faults.enabled:
        raise PolicyError("policy oracle: a centralised reference that sees the whole lane "
                          "sequence; V2V/sensing faults (--v2v-loss, --obs-noise-*, --sensor-"
                          "dropout, ...) do not apply to it (run it without fault options)")


# ------------------------------------------------------------------------------ pure logic


# ------------------------------------------------------------------------------ controller


def _same(a: list[str], b: list[str]) -> bool:
    return a is b or a == b


def _windows_key(win: tuple[NDArray, NDArray]) -> bytes:
    """``mix_windows`` as one bytes value (a cheaper equality test than two array_equal)."""
    return win[0].tobytes() + win[1].tobytes()


class Fleet:
    """The vehicles in the simulation, kept from SUMO's bulk departed / arrived id lists."""

    def __init__(self, ids: list[str] | None = None) -> None:
        self.ids: list[str] = list(ids or [])
        self.n_seen = len(self.ids)
        self.first: str | None = self.ids[0] if self.ids else None

    def update(self, departed: tuple[str, ...], arrived: tuple[str, ...]) -> bool:
        """Apply one step's lists; True if the set changed (``ids`` is then a new list)."""
        if not departed and not arrived:
            return False
        ids = self.ids
        if departed:
            if self.first is None:
                self.first = departed[0]
            ids = ids + list(departed)
            self.n_seen += len(departed)
        if arrived:  # after the departures: a vehicle may enter and leave in one step
            gone = set(arrived)
            ids = [v for v in ids if v not in gone]
        self.ids = ids
        return True


@dataclass(frozen=True)
class _Reorder:
    """Old road rows -> new road rows, for ``PlatoonController._reorder``."""

    src: NDArray[np.int64]  # the old row of each new row; -1 = entered since
    have: NDArray[np.bool_]  # new rows that were on the road before
    new_of_old: NDArray[np.int64]  # the new row of each old row (-3 = gone), one spare slot
    n_old: int  # distinct vehicles of the old order

    @classmethod
    def between(cls, old_ids: list[str], ids: list[str]) -> _Reorder:
        old = {v: k for k, v in enumerate(old_ids)}
        src = np.array([old.get(v, -1) for v in ids], dtype=np.int64)
        have = src >= 0
        # platoon ids are road indices: map the old indices to the new ones (-3 = gone)
        new_of_old = np.full(len(old_ids) + 1, -3, dtype=np.int64)
        new_of_old[src[have]] = np.flatnonzero(have)
        return cls(src, have, new_of_old, len(old))

    def perm(self, arr: NDArray, fill: float) -> NDArray:
        """``arr`` (old rows) in the new order; ``fill`` for the vehicles that entered."""
        out = np.full(len(self.src), fill, dtype=arr.dtype)
        out[self.have] = arr[self.src[self.have]]
        return out

    def renumber(self, pid: NDArray) -> None:
        """Platoon ids (old road rows, negative = none) to new road rows, in place."""
        ok = pid >= 0
        pid[ok] = self.new_of_old[pid[ok]]


class PlatoonController:
    """Stateful shell around the pure logic.  Call ``step(t)`` after every simulation step
    (or wrap it with ``adapter.ListenerAdapter``); ``update(t, state)`` when the caller
    already read the vehicle state this step (the run loop does, to read it only once).

    Per-vehicle state is a struct of arrays aligned with the road order of the last control
    round (re-permuted when vehicles enter or leave).  A round whose inputs are the same
    as the last one's (same topology, same range checks) is skipped: the policy is a
    deterministic function of the observations, so it would decide the same.
    """

    def __init__(self, adapter: SumoAdapter, policy: Policy, cfg: ControllerConfig,
                 *, catalog: Catalog) -> None:
        self.adapter = adapter
        policy = as_policy(policy)  # a foreign object completed to the Policy contract
        check_policy(policy, cfg)
        self.policy = policy
        self.cfg = cfg
        self.catalog = catalog
        self.topo_cfg = TopologyConfig(scheme=policy.scheme, l_max=cfg.l_max,
                                       comm_range_m=cfg.comm_range_m, bridging=cfg.bridging)
        self._headways = cfg.params.headways()
        # a policy may declare deterministic = False (e.g. time-varying): never skip its rounds
        self._cacheable = policy.deterministic
        # PS1 / PS2 / none ignore the observations: the topology is a function of the types
        # and the range checks only, so a round with the same range checks decides the same
        self._obs_free = isinstance(policy, ConstantPolicy)
        self._paper = cfg.dynamics == Dynamics.PAPER
        self._ctrl_ms = round(cfg.control_interval_s * 1000)
        #: vehicle -> (type code, its own vType, its vType's limits as SUMO holds them)
        self._info: dict[str, tuple[int, str, VTypeLimits]] = {}
        self._limit_rows: dict[str, tuple[float, ...]] = {}  # vType -> _read_vehicles' row
        self._limits: dict[str, VTypeLimits] = {}  # vType -> limits
        #: (base vType, pattern) of every derived pattern vType loaded or created
        self._derived: set[tuple[str, int]] = {
            (b, p) for b, pats in catalog.resolution.bases for p in pats}
        self.runtime_vtypes: dict[str, str] = {}  # vType created at run time -> type name
        self._ids: list[str] = []
        self._fleet: Fleet | None = None  # step(): the vehicles, from departed/arrived lists
        #: the disturbance vehicle: never commanded (set by the run loop; None = none)
        self.leader_id: str | None = None
        self._init_vehicle_arrays()
        self._init_round_state(policy)
        self._init_counters()
        self.lanes: LaneMonitor | None = None  # set on the first multi-lane state
        self.faults = None  # FaultMonitor when cfg.faults is set
        if cfg.faults is not None:
            from platoonctl.sumo.faults import FaultMonitor

            self.faults = FaultMonitor(cfg.faults, cfg.control_interval_s, cfg.dynamics.value)

    def _init_vehicle_arrays(self) -> None:
        """The per-vehicle struct of arrays, empty (no vehicle on the road yet)."""
        self.types = np.zeros(0, dtype=np.int8)
        self.length = np.zeros(0)
        self.min_gap = np.zeros(0)
        self._accel = np.zeros(0)
        self._edecel = np.zeros(0)
        self._vmax = np.zeros(0)
        self._vdes = np.zeros(0)
        self._vdes_due = True  # re-read the lane speed limits (every control interval)
        self._base: list[str] = []
        self._tau0 = np.zeros(0)
        self._pattern = np.zeros(0, dtype=np.int8)
        self._tau = np.zeros(0)
        self._target = np.zeros(0)
        self._pid = np.zeros(0, dtype=np.int32)
        self._z = np.zeros(0, dtype=np.int32)
        self._is_paper = np.zeros(0, dtype=bool)
        self._ctv = np.zeros(0, dtype=np.int64)
        self._ctv0 = np.zeros(0, dtype=np.int64)
        self._has_ctv = np.zeros(0, dtype=bool)
        self._chk_rows = np.zeros(0, dtype=np.int64)
        self._chk_ctv = np.zeros(0, dtype=np.int64)
        #: multi-lane roads: lane key of each row and the first row of each lane block
        #: (``core.lane_order``); None / [0] on one lane
        self._lane: NDArray[np.int64] | None = None
        self._starts = np.zeros(1, dtype=np.intp)
        self._first = np.zeros(0, dtype=bool)
        self._t = 0.0
        self._state: VehicleState | None = None
        self._round_in_range: NDArray[np.bool_] | None = None
        #: lane block (types, actions, range checks) -> its topology (multi-lane roads)
        self._lane_cache: dict[bytes, Topology] = {}

    def _init_round_state(self, policy: Policy) -> None:
        """What the control rounds remember between them, and when they may skip a round."""
        self._n_ramping = 0  # vehicles whose headway is still ramping up; -1 = recount
        #: the ramping vehicles: [row, id, target, tau, clean pattern vType, CACC] (_ramp)
        self._ramping: list[list] = []
        self._ramp_inc = self.cfg.headway_ramp_s_per_s * self.cfg.control_interval_s
        self._skip = 0  # rounds whose range checks cannot differ from the last computed ones
        self._in_range: NDArray[np.bool_] | None = None
        self._stable = False
        self._paper_cache: tuple[NDArray, NDArray, list[str], PaperRows] | None = None
        self._carry: Topology | None = None  # last topology, re-ordered (vehicles came/left)
        self.topology: Topology | None = None
        # fresh fault draws every round: no round may be skipped as "same inputs"; nor for an
        # observation-version-2 policy, whose inputs (the told v_e, local mix within
        # range) change with every round even when the topology and range checks do not
        self._contextual = not self._obs_free and policy.obs_version >= 2
        #: the oracle (policy.oracle.SequenceOracle): it decides in its own round
        #: (_oracle_round) on the types, range checks and a v_e from the measured speeds
        self.oracle = policy if is_oracle(policy) else None
        cfg = self.cfg
        # ... nor for the oracle, whose v_e follows the measured speeds: its own round compares
        # its inputs (cheap) and re-solves only when they changed
        self._may_skip = ((cfg.faults is None or not cfg.faults.enabled)
                          and not self._contextual and self.oracle is None)
        # ... but on the v_e grid it was trained on, a contextual policy's observations repeat
        # exactly once the road settles: such a round is answered from the last (_control)
        self._v_grid = v_e_grid(policy) if self._contextual else None
        self._last_obs: NDArray[np.float32] | None = None
        self._obs_prev: Topology | None = None  # the topology _last_obs was observed on
        self._csum: NDArray[np.int64] | None = None  # type_csum of self.types (local mix)
        self._last_actions: NDArray[np.int8] | None = None  # of the current topology
        #: the local mix windows and v_e the last observations were built with (None: not
        #: known, the observations came from observe)
        self._obs_win: bytes | None = None  # _windows_key
        self._obs_ve: float | None = None
        self._speed_rule = OperatingSpeed()  # the told v_e, one rule (core.speeds)
        self._speed_state = SpeedState()
        #: multi-lane: lane key -> the told v_e's state of that lane (``_measured_v_e``)
        self._lane_speed_states: dict[int, SpeedState] = {}
        #: this road order's oracle actions by (range checks, v_e): a solve is a function of
        #: the types (fixed until a reorder), the range checks and v_e only
        self._oracle_cache: dict[tuple[bytes, float], NDArray[np.int8]] = {}
        #: the (range checks, v_e) the current topology was decided on (None: none yet)
        self._oracle_key: tuple[bytes, float] | None = None

    def _init_counters(self) -> None:
        """The run's counters (the summary reports them)."""
        self.n_commands = 0
        self.n_clipped = 0
        self.n_speed_capped = 0
        self.n_safety_capped = 0
        self.n_brake_clipped = 0
        self.n_law_steps = 0  # vehicle-steps driven by the paper laws (the clips' denominator)
        self.n_rounds = 0
        self.n_decisions = 0
        self.n_same_decisions = 0  # policy calls that decided as the last round: no rebuild
        self.n_policy_calls = 0  # rounds that asked the policy
        self.n_policy_reused = 0  # rounds answered from the last call: the same observations
        self.oracle_v_e_rounds: dict[float, int] = {}  # oracle: rounds decided at each v_e
        self.n_oracle_held = 0  # oracle: rounds whose v_e was held (far from equilibrium)

    # -- per vehicle, resolved once when it first appears
    def _vehicle(self, vid: str) -> tuple[int, str, VTypeLimits]:
        info = self._info.get(vid)
        if info is None:
            a = self.adapter
            vt = a.type_id(vid)
            own = a.vehicle_param(vid, TYPE_PARAM) if self.catalog.vehicle_params else ""
            if not own and not self.catalog.knows(vt):  # a vType created while running
                code = self.catalog.type_of_runtime(vid, vt, a.vtype_param(vt, TYPE_PARAM))
                self.runtime_vtypes.setdefault(vt, TYPE_NAMES[code])
            else:
                code = self.catalog.type_of(vid, vt, own)
            if not own:  # FCD and replay read the type from the param
                a.set_parameter(vid, TYPE_PARAM, TYPE_NAMES[code])
            lim = self._limits.get(vt)
            if lim is None:
                lim = self._limits[vt] = a.vtype_limits(vt)
            if IS_CONNECTED[code]:
                self._ensure_derived(vt, code)
            info = (code, vt, lim)
            self._info[vid] = info
        return info

    def _ensure_derived(self, base: str, code: int) -> None:
        """The pattern vTypes of a CAV/CHV's own vType; created now (libsumo vehicletype.copy
        of the run's template + setters) if the run's additional file does not hold them (a
        vType created at run time, or a vehicle whose own param makes it CAV/CHV)."""
        for pat in TYPE_PATTERNS[VehicleType(code)]:
            if (base, int(pat)) not in self._derived:
                self.adapter.derive_vtype(template_id(int(pat)), derived_id(base, int(pat)),
                                          base, float(self._headways[int(pat)]))
                self._derived.add((base, int(pat)))

    @property
    def ids(self) -> list[str]:
        """The vehicles in road order of the last control round (aligned with ``types``)."""
        return self._ids

    def length_of(self, vid: str) -> float:
        """Length of a vehicle's own vType [m]."""
        return self._vehicle(vid)[2].length

    def vclass_of(self, vid: str) -> str:
        """SUMO vClass of a vehicle's own vType."""
        return self._vehicle(vid)[2].vclass

    def min_gaps(self) -> list[float]:
        """minGap of every vehicle seen so far (its own vType, as SUMO holds it) [m]."""
        return [i[2].min_gap for i in self._info.values()]

    def vehicle_types(self) -> dict[str, tuple[str, str]]:
        """Every vehicle seen so far -> (platoonctl type name, its own vType)."""
        return {v: (TYPE_NAMES[i[0]], i[1]) for v, i in self._info.items()}

    def set_leader(self, vid: str) -> None:
        """Exempt ``vid`` (the disturbance vehicle) from all commands."""
        self.leader_id = vid
        self.adapter.set_parameter(vid, "pattern", "leader")
        if vid in self._ids and self._is_paper[self._ids.index(vid)]:
            self.adapter.set_speed_mode(vid, DEFAULT_SPEED_MODE)  # SUMO's checks again
        self._paper_cache = None
        self._carry, self.topology = self.topology, None  # re-plan with it exempt
        self._stable, self._skip = False, 0

    def replan(self) -> None:
        """Decide afresh at the next control round even if its inputs repeat the last
        round's: the policy's rule itself changed (the SUMO env's held actions,
        ``platoonctl.envs.sumo_episode``), so a repeated input no longer means a repeated
        decision."""
        self._stable, self._skip = False, 0
        self._last_obs = self._last_actions = None
        self._oracle_key = None

    def _reorder(self, ids: list[str], lane: NDArray[np.int64] | None = None) -> None:
        """New lane order (vehicles entered, left or changed lane, overlap after a
        collision): permute."""
        self._last_obs = self._csum = self._last_actions = None  # other rows now
        self._oracle_cache = {}  # other types, other range-check rows
        self._oracle_key = None
        moved = _Reorder.between(self._ids, ids)
        self._permute_commanded(moved)
        old_ids, old_lane = self._ids, self._lane
        self._ids = ids  # the caller's list: an identity check is enough while it is reused
        self._set_lanes(lane)
        if len(self.types) == moved.n_old == len(old_ids) and moved.n_old:
            self._permute_vehicles(ids, moved)
        else:
            self._read_vehicles(ids)
        self._find_ctvs()
        # the last topology in the new order (entering vehicles: no platoon): the next round's
        # observations see the platoons as they were, not a road without platoons
        self._carry = self._carried_topology(moved)
        if self.lanes is not None and lane is not None:
            self._carry = self.lanes.reorder(old_ids, old_lane, ids, lane, self._carry,
                                             self.topology, self._t)
        self._in_range = None
        self._stable = False
        self._skip = 0
        self._n_ramping = -1
        self.topology = None
        self._paper_cache = None

    def _permute_commanded(self, moved: _Reorder) -> None:
        """What the vehicles were last told, in the new order (new vehicles: nothing yet)."""
        pid = moved.perm(self._pid, -2)  # -2: never told, so the first round sets the param
        moved.renumber(pid)
        self._pid = pid
        self._pattern = moved.perm(self._pattern, NO_PATTERN)
        self._tau = moved.perm(self._tau, 0.0)
        self._target = moved.perm(self._target, 0.0)
        self._z = moved.perm(self._z, -1)
        self._is_paper = moved.perm(self._is_paper, False)

    def _read_vehicles(self, ids: list[str]) -> None:
        """Types and vType limits of the vehicles ``ids`` (road order), from ``_vehicle``."""
        info = [self._vehicle(v) for v in ids]
        n = len(info)
        self.types = np.fromiter((i[0] for i in info), dtype=np.int8, count=n)
        self._base = [i[1] for i in info]
        # one row of limits per vType, built once (a reorder re-reads every vehicle)
        rows = self._limit_rows
        lim = np.array([rows.get(i[1]) or self._limit_row(i[1], i[2]) for i in info],
                       dtype=np.float64).reshape(n, 6)
        (self.length, self.min_gap, self._tau0, self._accel, self._edecel,
         self._vmax) = (np.ascontiguousarray(lim[:, j]) for j in range(6))
        self._vdes = self._vmax.copy()
        self._vdes_due = True

    def _permute_vehicles(self, ids: list[str], moved: _Reorder) -> None:
        """``_read_vehicles`` by permutation: the rows of the vehicles still on the road are
        their old rows (types and limits are fixed per vehicle, cached in ``_info``); only
        the vehicles that entered are looked up.  Same arrays, a fraction of the cost."""
        src, have = moved.src, moved.have
        keep = src[have]
        cols = (self.types, self.length, self.min_gap, self._tau0, self._accel,
                self._edecel, self._vmax)
        out = [np.empty(len(ids), dtype=c.dtype) for c in cols]
        for o, c in zip(out, cols, strict=True):
            o[have] = c[keep]
        base = self._base
        new_base = [base[j] if j >= 0 else "" for j in src.tolist()]
        entered = np.flatnonzero(~have).tolist()
        if entered:
            rows = self._limit_rows
            for k in entered:
                code, vt, lim = self._vehicle(ids[k])
                new_base[k] = vt
                vals = (code, *(rows.get(vt) or self._limit_row(vt, lim)))
                for o, x in zip(out, vals, strict=True):
                    o[k] = x
        (self.types, self.length, self.min_gap, self._tau0, self._accel, self._edecel,
         self._vmax) = out
        self._base = new_base
        self._vdes = self._vmax.copy()
        self._vdes_due = True

    def _limit_row(self, vtype: str, lim: VTypeLimits) -> tuple[float, ...]:
        """``_read_vehicles``' columns of a vType's limits (cached per vType)."""
        row = (lim.length, lim.min_gap, lim.tau, lim.accel, lim.emergency_decel, lim.max_speed)
        self._limit_rows[vtype] = row
        return row

    def _set_lanes(self, lane: NDArray[np.int64] | None) -> None:
        """The lane blocks of the new order (``core.lane_order``; rows already in it)."""
        n = len(self._ids)
        if lane is None:
            self._lane, self._starts = None, np.zeros(min(n, 1), dtype=np.intp)
        else:
            if self.lanes is None:
                self.lanes = LaneMonitor(self.cfg.lane_change, self._headways, self.cfg.l_max)
            self._lane = lane
            self._starts = np.flatnonzero(np.concatenate(([True], lane[1:] != lane[:-1]))) if n else \
                np.zeros(0, dtype=np.intp)
        self._first = np.zeros(n, dtype=bool)
        self._first[self._starts] = True

    def _spacing(self, pos: NDArray[np.float64]) -> NDArray[np.float64]:
        """Front-to-front distances to the vehicle ahead in the same lane (0: none)."""
        if self._lane is None:
            return spacing_front_to_front(pos)
        return lane_spacing(pos, self._starts)

    def _build(self, actions: NDArray[np.int8], spacing: NDArray[np.float64] | None
               ) -> Topology:
        """The topology of every lane (one lane: ``build_topology``)."""
        if self._lane is None:
            return build_topology(self.types, actions, self.topo_cfg, spacing_m=spacing)
        if spacing is None:
            spacing = np.zeros(len(actions))
        return lane_topology(self.types, actions, self.topo_cfg, self._starts, spacing,
                             in_range=self._round_range(), cache=self._lane_cache)

    def _round_range(self) -> NDArray[np.bool_] | None:
        """This round's range checks per row (False where no CTV), for the per-lane cache:
        a lane's topology is a function of its types, actions and range checks."""
        rng = self._round_in_range
        if rng is None:
            return None
        out = np.zeros(len(self._ids), dtype=bool)
        out[self._chk_rows] = rng
        return out

    def _find_ctvs(self) -> None:
        """Each vehicle's CTV (the nearest connected vehicle ahead in its lane; -1 = none),
        whose distance the range checks of every round measure."""
        is_c = IS_CONNECTED[self.types]
        self._ctv = lane_ctv(is_c, self._starts)
        self._has_ctv = is_c & (self._ctv >= 0)
        self._ctv0 = np.maximum(self._ctv, 0)
        # the range checks: the rows with a CTV and their CTVs
        self._chk_rows = np.flatnonzero(self._has_ctv)
        self._chk_ctv = self._ctv[self._chk_rows]

    def _carried_topology(self, moved: _Reorder) -> Topology | None:
        """The current topology permuted to the new order, or None if there is none (or it
        is not of the old order)."""
        topo = self.topology
        if topo is None or len(topo.z) != moved.n_old:
            return None
        cpid = moved.perm(topo.platoon_id, -1)
        moved.renumber(cpid)
        cpid[cpid < 0] = -1
        return Topology(platoon_id=cpid.astype(topo.platoon_id.dtype),
                        z=moved.perm(topo.z, 0), size=moved.perm(topo.size, 0),
                        pattern=moved.perm(topo.pattern, NO_PATTERN),
                        headway_s=moved.perm(topo.headway_s, 0.0),
                        joined=moved.perm(topo.joined, False))

    def step(self, t: float) -> None:
        """Plugin use (``ListenerAdapter``): read the state and run ``update``."""
        a = self.adapter
        if self._fleet is None:
            self._fleet = Fleet(list(a.vehicle_ids()))
        else:
            self._fleet.update(a.departed_ids(), a.arrived_ids())
        state = a.read_state(self._fleet.ids, with_accel=False)
        self._fleet.ids = state.ids
        self.update(t, state)

    def update(self, t: float, state: VehicleState, dt: float | None = None) -> None:
        ids = state.ids
        if not ids:
            if self._ids:
                self._reorder(ids)
            return
        self._t = t
        if (self.topology is None or round(t * 1000) % self._ctrl_ms == 0
                or not self._same_order(state)):
            self._control(state)
        if self._paper:
            self._paper_step(state, dt if dt is not None else self.adapter.step_length())

    # -- control round
    def _control(self, state: VehicleState) -> None:
        """One control round: the range checks, then (unless the inputs are the last
        round's) a decision and the commands it changes."""
        ids = state.ids
        if not self._same_order(state):
            self._reorder(ids, state.lane)
        self._state = state
        self.n_rounds += 1
        if self.lanes is not None and self.topology is not None and self._lane is not None \
                and len(self.topology.z) == len(ids):
            self.lanes.account(self._lane, self.topology, self._starts)  # driven since
        if self.lanes is not None and (self.lanes.wishes(self.adapter, ids, self._t)
                                       or self.lanes.busy and self._veto_due(state)):
            # a member leaves first, or a hold-off / leave-first ends: decide this round
            self._stable = False
        self._vdes_due = True
        stable = self._stable and self._cacheable and self._in_range is not None
        if self._skip > 0 and self._in_range is not None:
            # the range checks cannot have changed yet (see _skip): the last round's, which
            # every round leaves in _in_range (equal, or adopted with its topology)
            self._skip -= 1
            if stable:  # same inputs, same topology
                self._repeat_round()
                return
            in_range = self._in_range
        else:
            in_range = self._range_checks(state.pos)
            if stable and np.array_equal(in_range, self._in_range):
                self._repeat_round()  # same topology as the last round: count it again
                return
        self._round_in_range = in_range
        prev, carried = self._previous_topology(len(ids))
        topo = self._decide_round(prev, state, in_range, self._measured_v_e(state.speed))
        if topo is None:  # the same decisions as the last round: nothing to apply
            self._ramp()
            return
        self._adopt(ids, topo, prev, carried, in_range)

    def _veto_due(self, state: VehicleState) -> bool:
        """Some lane veto (``LaneMonitor.veto``) ends this round."""
        assert self.lanes is not None
        return self.lanes.veto_due(ids=state.ids, types=self.types,
                                   spacing=self._spacing(state.pos), speed=state.speed,
                                   length=self.length, min_gap=self.min_gap, t=self._t)

    def _same_order(self, state: VehicleState) -> bool:
        """The rows are the last round's: the same vehicles in the same lanes, same order."""
        if not _same(state.ids, self._ids):
            return False
        lane = state.lane
        return lane is None and self._lane is None or (
            lane is not None and self._lane is not None and np.array_equal(lane, self._lane))

    def _repeat_round(self) -> None:
        """A round whose topology is the last one's: count it (faults) and ramp on."""
        if self.faults is not None:
            self.faults.repeat()
        self._ramp()

    def _range_checks(self, pos: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the CTV of each vehicle that has one (the rows ``_chk_rows``) is within
        communication range; sets ``_skip``, the rounds before any check can flip (relative
        speeds stay below V_REL_MAX_MPS)."""
        dist = pos[self._chk_ctv] - pos[self._chk_rows]
        R = self.cfg.comm_range_m
        if dist.size:
            margin = float(np.abs(dist - R).min())
            per_round = V_REL_MAX_MPS * self.cfg.control_interval_s
            self._skip = min(10**6, max(0, int(margin / per_round) - 1))
        else:
            self._skip = 10**6
        return dist < R

    def _previous_topology(self, n: int) -> tuple[Topology, bool]:
        """(the topology the observations are built from, whether it is the one carried
        over a reorder): the current one, the carried one, or one without platoons."""
        carried = self.topology is None and self._carry is not None
        prev = self.topology if self.topology is not None else self._carry
        if prev is None:
            self._round_in_range = None  # no range checks of these rows yet: no cache
            prev = self._build(np.zeros(n, dtype=np.int8), None)
        else:
            self._carry = None
        return prev, carried

    def _measured_v_e(self, speed: NDArray[np.float64]) -> float | tuple[float, ...] | None:
        """v_e told to observation-version-2 policies (None for other policies): the front
        vehicle's held speed (``told_v_e``, ``core.speeds.OperatingSpeed``).  On a multi-lane
        road one per lane block, in block order: each lane's front vehicle, held by the
        lane key's own ``SpeedState`` (a lane's v_e is its own traffic's)."""
        if not self._contextual:
            return None
        t = self._control_time_s()
        if self._lane is None:
            return told_v_e(speed, self._v_grid, t, self._speed_state, self._speed_rule)
        states = self._lane_speed_states
        return tuple(
            told_v_e(speed[a:a + 1], self._v_grid, t,
                     states.setdefault(key, SpeedState()), self._speed_rule)  # type: ignore[misc]
            for a, key in zip(self._starts.tolist(), self._lane[self._starts].tolist(),
                              strict=True))

    def _control_time_s(self) -> float:
        """Time of this control round since the controller started [s]."""
        return self.n_rounds * self.cfg.control_interval_s

    def _decide_round(self, prev: Topology, state: VehicleState,
                      in_range: NDArray[np.bool_], v_measured: float | None) -> Topology | None:
        """The round's new topology (None: exactly the current one, see _context_round).

        Every policy but the oracle is asked through ``_act`` (the one route to its
        ``act``): observations (with faults: as the members see them; a context-reading
        policy's: rebuilt only where they can differ) -> actions -> topology."""
        if self.oracle is not None:
            return self._oracle_round(prev, state, in_range)
        spacing = self._spacing(state.pos)
        faults = self.faults
        if faults is not None and faults.proc is not None:
            obs, draw = faults.seen(self.types, prev, self.policy, self.topo_cfg, spacing,
                                    v_measured)
            return faults.topology(self.types, prev, self._act(obs), self.topo_cfg, spacing,
                                   draw, state.speed)
        if self._contextual:
            return self._context_round(prev, spacing, in_range, v_measured)
        obs = None if self._obs_free else observe(self.types, prev, self.policy, spacing,
                                                  self.cfg.comm_range_m, v_measured,
                                                  self._starts)
        topo = self._build(self._act(obs, spacing), spacing)
        if faults is not None:
            faults.count_ideal(self.types, topo)
        return topo

    def _act(self, obs: NDArray[np.float32] | None,
             spacing: NDArray[np.float64] | None = None) -> NDArray[np.int8]:
        """The policy's actions on this round's observations (None: PS1 / PS2 / none, which
        observe nothing); the one place a control round asks the policy.  On a multi-lane
        road the lanes' vetoes follow (cut-in hold-offs, leave-first; ``sumo.lanes``)."""
        self.n_policy_calls += 0 if self._obs_free else 1
        actions = join_actions(self.types, self.policy, obs)
        if self.lanes is not None and spacing is not None and self._state is not None:
            actions = self.lanes.veto(actions, self._ids, self.types, spacing,
                                      self._state.speed, self.length, self.min_gap, self._t)
        return actions

    def _adopt(self, ids: list[str], topo: Topology, prev: Topology, carried: bool,
               in_range: NDArray[np.bool_]) -> None:
        """Make ``topo`` (decided on ``prev``) the current topology and command it; the next
        rounds may be skipped if it repeats ``prev`` (``_stable``)."""
        self.n_decisions += 1
        self._stable = self._may_skip and self._obs_free or (
                        self._may_skip and (self.topology is not None or carried)
                        and np.array_equal(topo.z, prev.z)
                        and np.array_equal(topo.pattern, prev.pattern)
                        and np.array_equal(topo.platoon_id, prev.platoon_id))
        self._in_range = in_range
        self.topology = topo
        if self._apply(ids, topo):
            self._n_ramping = -1  # new commands: recount the ramping rows
        if self.lanes is not None and self._lane is not None:
            self.lanes.adopted(self.adapter, ids, self._lane, prev, topo, self.types)
        self._ramp()

    def _context_round(self, prev: Topology, spacing: NDArray[np.float64],
                       in_range: NDArray[np.bool_], v_e: float | None) -> Topology | None:
        """A context-reading policy's round without faults: the new topology, or None when it
        is exactly the current one (the same observations, or the same decisions, and the
        same range checks as the round that formed it)."""
        R = self.cfg.comm_range_m
        key = None
        if self._last_obs is not None and prev is self._obs_prev and self._lane is None:
            win = mix_windows(spacing, R)
            key = _windows_key(win)
            if v_e == self._obs_ve and key == self._obs_win:
                obs = self._last_obs  # same v_e, same local mix windows: the same context
            else:
                if self._csum is None:
                    self._csum = type_csum(self.types)
                obs = observe_again(self._last_obs, self._csum, spacing, R,
                                    float(v_e), win)  # type: ignore[arg-type]
        else:
            obs = observe(self.types, prev, self.policy, spacing, R, v_e, self._starts)
        self._obs_win, self._obs_ve = key, v_e  # of obs (= _last_obs after this round)
        same_range = (prev is self.topology and self._in_range is not None
                      and (in_range is self._in_range
                           or np.array_equal(in_range, self._in_range)))
        if (same_range and self._cacheable and self._last_obs is not None
                and (obs is self._last_obs or np.array_equal(obs, self._last_obs))):
            # the last round decided on these very observations and range checks, and the
            # decision depends on nothing else: it would build this same topology again
            self.n_policy_reused += 1
            self._obs_prev = prev  # obs == _last_obs, now observed on this topology
            if self.faults is not None:
                self.faults.repeat()
            return None
        self._last_obs, self._obs_prev = obs, prev
        return self._topology_of(self._act(obs, spacing), same_range, spacing)

    def _topology_of(self, actions: NDArray[np.int8], same_range: bool,
                     spacing: NDArray[np.float64]) -> Topology | None:
        """The topology of a round's decisions, or None when they and the range checks are
        the last round's (``build_topology`` would give the current topology again)."""
        if same_range and self._last_actions is not None and np.array_equal(
                actions, self._last_actions):
            self.n_same_decisions += 1
            if self.faults is not None:
                self.faults.repeat()
            return None
        self._last_actions = actions
        topo = self._build(actions, spacing)
        if self.faults is not None:
            self.faults.count_ideal(self.types, topo)
        return topo

    def _oracle_round(self, prev: Topology, state: VehicleState,
                      in_range: NDArray[np.bool_]) -> Topology | None:
        """The oracle's round: the new topology, or None when it is exactly the current one.

        Solved only for inputs this road order has not seen (the range checks and v_e; the
        types are fixed until a reorder, which clears the cache)."""
        oracle = self.oracle
        assert oracle is not None
        front = oracle.rule.snap(float(state.speed[0]))
        v_e = self._speed_rule.next(front, self._control_time_s(), self._speed_state)
        self.n_oracle_held += int(v_e != front)
        self.oracle_v_e_rounds[v_e] = self.oracle_v_e_rounds.get(v_e, 0) + 1
        key = (in_range.tobytes(), v_e)
        if key == self._oracle_key and prev is self.topology:
            # the inputs the current topology was decided on: the same topology (the usual
            # round, answered without a solve or an array comparison)
            self.n_policy_reused += 1
            if self.faults is not None:
                self.faults.repeat()
            return None
        spacing = spacing_front_to_front(state.pos)
        actions = self._oracle_cache.get(key)
        if actions is None:
            self.n_policy_calls += 1
            actions = oracle.actions(self.types, spacing, self.topo_cfg, v_e)
            if len(self._oracle_cache) >= ORACLE_CACHE_SIZE:
                self._oracle_cache.clear()
            self._oracle_cache[key] = actions
        else:
            self.n_policy_reused += 1
        same_range = (prev is self.topology and self._in_range is not None
                      and (in_range is self._in_range
                           or np.array_equal(in_range, self._in_range)))
        self._oracle_key = key  # the topology below (new or the current one) answers these inputs
        return self._topology_of(actions, same_range, spacing)

    @property
    def oracle_v_e(self) -> float | None:
        """The v_e the oracle decided the last round at [m/s] (None: no oracle round yet)."""
        return self._speed_state.v_e if self.oracle is not None else None

    def oracle_counters(self) -> dict:
        """The oracle's round counters for the run's summary (empty for another policy)."""
        if self.oracle is None:
            return {}
        return {"solves": self.n_policy_calls, "rounds_reused": self.n_policy_reused,
                "rounds_v_e_held": self.n_oracle_held,
                "v_e_last_mps": self._speed_state.v_e,
                "rounds_by_v_e": {f"{v:g}": n for v, n in sorted(self.oracle_v_e_rounds.items())}}

    def _apply(self, ids: list[str], topo: Topology) -> bool:
        """Command ``topo``'s changes; True when some pattern changed (the headways and
        their ramps may have: ``_ramp`` recounts its rows)."""
        a = self.adapter
        lead = np.zeros(len(ids), dtype=bool)
        if self.leader_id is not None:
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
            return False
        ramp = self.cfg.headway_ramp_s_per_s > 0
        for k in np.flatnonzero(changed).tolist():
            vid = ids[k]
            pat = int(new[k])
            old = int(self._pattern[k])
            self._pattern[k] = pat
            if not IS_CONNECTED[self.types[k]]:  # AV, HV: the user's vType, untouched
                a.set_parameter(vid, "pattern", PATTERN_NAMES[pat])
                self._tau[k] = self._target[k] = float(self._headways[pat])  # paper law's T
                if self._paper and PATTERN_MODEL[pat] != Model.IDM and not self._is_paper[k]:
                    self._is_paper[k] = True  # paper dynamics: the Appendix B ACC law
                    a.set_speed_mode(vid, PAPER_SPEED_MODE)
                continue
            self.n_commands += 1
            target = float(self._headways[pat])
            # first command: ramp up from the headway of the vehicle's own vType
            cur = float(self._tau0[k]) if old == NO_PATTERN else float(self._tau[k])
            a.set_type(vid, derived_id(self._base[k], pat))
            a.set_parameter(vid, "pattern", PATTERN_NAMES[pat])
            if ramp and target > cur + 1e-9:
                a.set_tau(vid, cur)
            else:
                cur = target
            self._tau[k] = cur
            self._target[k] = target
            if PATTERN_MODEL[pat] == Model.CACC:
                a.set_cacc_override(vid, 3)
            if self._paper and PATTERN_MODEL[pat] != Model.IDM and not self._is_paper[k]:
                self._is_paper[k] = True
                a.set_speed_mode(vid, PAPER_SPEED_MODE)
        self._paper_cache = None
        return True

    def _ramp(self) -> None:
        """One ramp increment of every headway still below its target (the ramping rows are
        listed once per recount, when the commands or the road order changed)."""
        if self._n_ramping == 0 or self._ramp_inc <= 0:
            return
        if self._n_ramping < 0:
            self._ramping = [
                [k, self._ids[k], float(self._target[k]), float(self._tau[k]),
                 derived_id(self._base[k], int(self._pattern[k])),
                 PATTERN_MODEL[int(self._pattern[k])] == Model.CACC]
                for k in np.flatnonzero(self._tau < self._target - 1e-12).tolist()]
        a = self.adapter
        inc = self._ramp_inc
        tau = self._tau
        still = []
        for r in self._ramping:
            k, vid, target, cur, clean, cacc = r
            new = min(target, cur + inc)
            tau[k] = new
            if new >= target - 1e-12:
                # back on the clean pattern vType (drops the private copy setTau made)
                a.set_type(vid, clean)
            else:
                a.set_tau(vid, new)
                r[3] = new
                still.append(r)
            if cacc:
                a.set_cacc_override(vid, 3)
        self._ramping = still
        self._n_ramping = len(still)

    # -- paper dynamics, every step
    def _paper_step(self, state: VehicleState, dt: float) -> None:
        ids = state.ids
        if not self._same_order(state):
            return  # reordered since the last control round; the next round fixes it
        if self._paper_cache is None:
            model = np.where(self._is_paper & (self._pattern >= 0),
                             PATTERN_MODEL[np.maximum(self._pattern, 0)], Model.IDM
                             ).astype(np.int8)
            if self.leader_id in ids:
                model[ids.index(self.leader_id)] = Model.IDM
            idx = np.flatnonzero(model != Model.IDM)
            rows = PaperLimits(self._accel, self._edecel, self._vmax, self._vdes).rows(
                idx, dt, None if self._lane is None else self._first)
            self._paper_cache = (model, idx, [ids[k] for k in idx.tolist()], rows)
            self._vdes_due = True
        model, idx, pids, rows = self._paper_cache
        if idx.size == 0:
            return
        if self.faults is not None and self.faults.perturbs_dynamics:
            gap_err, lead = self.faults.paper_inputs(state.speed, model)
        else:
            gap_err, lead = None, None
        if self._vdes_due:  # lane limit x speedFactor, re-read every control interval
            rows.v_des = np.minimum(self.adapter.allowed_speeds(pids), rows.max_speed)
            self._vdes_due = False
        st = paper_speeds(model, state.pos, state.speed, self._tau, dt, self.cfg, idx, gap_err,
                          lead, self.length, self.min_gap, rows)
        self.n_clipped += st.n_clipped
        self.n_speed_capped += st.n_speed_capped
        self.n_safety_capped += st.n_safety_capped
        self.n_brake_clipped += st.n_brake_clipped
        self.n_law_steps += idx.size
        self.adapter.set_speeds(pids, st.v_next)
