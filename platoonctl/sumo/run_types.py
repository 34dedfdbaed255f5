"""The value types of one SUMO run: its configuration (RunConfig, RecoveryRule), its plan
(Plan, DisturbanceSpec: everything resolved before SUMO starts) and its loop's outcome
(LoopResult, DisturbanceRun).

Both the runner (which builds and fills them) and the summary (which reads them) import them
from here, so building a run's summary does not import the runner.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core.faults import FaultConfig
from platoonctl.core.models import ModelParams
from platoonctl.core.topology import Bridging
from platoonctl.policy.base import Policy
from platoonctl.sumo.controller import ControllerConfig, Dynamics, LeaderProfile
from platoonctl.sumo.inputs import Scenario
from platoonctl.sumo.vtypes import UNMAPPED_CHOICES, Catalog, TypeMap


def _default_scenario() -> Path:
    """The bundled default scenario (platoonctl.resources: any working directory)."""
    from platoonctl.resources import default_scenario

    return default_scenario()


DEFAULT_SCENARIO = _default_scenario()


#: ``--platoon-lane-change`` (``sumo.lanes.LaneChange``)
LANE_CHANGE_CHOICES = ("free", "hold", "leave-first")

@dataclass(frozen=True)
class RecoveryRule:
    """Recovered when every vehicle is within tol_mps of v_recovery and stays so for hold_s."""

    tol_mps: float = 0.1
    hold_s: float = 10.0


@dataclass(frozen=True)
class RunConfig:
    scenario: Path = DEFAULT_SCENARIO
    policy: str = "ps2"
    dynamics: Dynamics = Dynamics.SUMO
    # the model profile of --policy oracle's objective: paper | sumo | a profile file; None =
    # the profile of the dynamics (sumo -> sumo, paper -> paper).  Only the oracle reads it
    model: str | None = None
    control_interval_s: float = 0.1
    sample_interval_s: float | None = None  # None = every step
    seed: int | None = None  # SUMO --seed; None = the scenario's
    out: Path | None = None
    end_s: float | None = None  # None = the scenario's end
    fcd_period_s: float = 0.1  # 0 = no FCD
    disturbance_start_s: float | None = None  # None = scenario.json suggestion or 600
    disturbance_decel: float = 1.0
    disturbance_duration_s: float = 3.0
    # recovery reference (and dev_max) [m/s]; None = the disturbance vehicle's measured
    # speed just before the dip (core.speeds.V_RECOVERY_NO_DISTURBANCE_MS without a disturbance)
    v_recovery: float | None = None
    l_max: int | None = None
    #: multi-lane roads: what platoon members may do (free | hold | leave-first; sumo.lanes)
    lane_change: str = "free"
    comm_range_m: float = 300.0
    bridging: Bridging = Bridging.TABLE2
    headway_ramp_s_per_s: float = 0.05
    recovery: RecoveryRule = field(default_factory=RecoveryRule)
    chunk_samples: int = 2000
    write_wide: bool = True
    # V2V/sensing faults; default none (FaultConfig()); None = no fault machinery at all
    faults: FaultConfig | None = field(default_factory=FaultConfig)
    # vType -> platoonctl type: 'car*=HV,cav=CAV' or '@file.toml|json' ("" = params only)
    type_map: str = ""
    unmapped: str = "error"  # type of vehicles nothing maps: error, HV or AV
    # disturbance vehicle: an id, "first" (the front vehicle on the road at the start) or "none";
    # None = the scenario.json suggestion (shipped scenarios: their leader), else none
    disturbance_vehicle: str | None = None
    # sumo-gui over TraCI instead of libsumo (--gui); the same co-simulation, coloured as the
    # replay; gui_delay_s: minimum wall time per step; gui_screenshot: a PNG of the view at
    # the run's last step
    gui: bool = False
    gui_binary: str = "sumo-gui"
    gui_delay_s: float = 0.0
    gui_screenshot: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenario", Path(self.scenario))
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "dynamics", Dynamics(self.dynamics))
        object.__setattr__(self, "bridging", Bridging(self.bridging))

        def pos(name: str, v: float | None, allow_none: bool = False, zero: bool = False):
            if v is None and allow_none:
                return
            ok = v is not None and np.isfinite(v) and (v >= 0 if zero else v > 0)
            if not ok:
                raise ValueError(f"{name}: must be {'>= 0' if zero else '> 0'}, got {v!r}")

        pos("control_interval", self.control_interval_s)
        pos("sample_interval", self.sample_interval_s, allow_none=True)
        pos("end", self.end_s, allow_none=True)
        pos("fcd_period", self.fcd_period_s, zero=True)
        pos("disturbance_start", self.disturbance_start_s, allow_none=True, zero=True)
        pos("disturbance_decel", self.disturbance_decel, zero=True)
        pos("disturbance_duration", self.disturbance_duration_s, zero=True)
        pos("v_recovery (alias v_ref)", self.v_recovery, allow_none=True)
        pos("range", self.comm_range_m, zero=True)
        pos("headway_ramp", self.headway_ramp_s_per_s, zero=True)
        pos("gui_delay", self.gui_delay_s, zero=True)
        if self.gui_screenshot is not None:
            object.__setattr__(self, "gui_screenshot", Path(self.gui_screenshot))
        if self.seed is not None and (int(self.seed) != self.seed or self.seed < 0):
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if self.l_max is not None and self.l_max < 2:
            raise ValueError(f"l_max: must be >= 2, got {self.l_max!r}")
        if self.lane_change not in LANE_CHANGE_CHOICES:
            raise ValueError(f"platoon_lane_change: must be one of "
                             f"{', '.join(LANE_CHANGE_CHOICES)}, got {self.lane_change!r}")
        if self.chunk_samples < 1:
            raise ValueError(f"chunk_samples: must be >= 1, got {self.chunk_samples!r}")
        if self.unmapped not in UNMAPPED_CHOICES:
            raise ValueError(f"unmapped: must be one of {', '.join(UNMAPPED_CHOICES)}, got "
                             f"{self.unmapped!r}")
        for k in ("disturbance_start_s", "end_s"):
            v = getattr(self, k)
            if v is not None and v > 1e7:
                raise ValueError(f"{k.removesuffix('_s')}: {v!r} s is beyond any simulation")

    def to_json(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, Path):
                d[k] = str(v)
            elif hasattr(v, "value"):
                d[k] = v.value
        return d


@dataclass(frozen=True)
class DisturbanceSpec:
    vehicle: str  # an id or "first"
    start_s: float
    source: str  # "option" | "scenario.json"


@dataclass(frozen=True)
class Plan:
    """Everything resolved before anything is written or SUMO starts."""

    scenario: Scenario
    policy: Policy
    catalog: Catalog
    type_map: TypeMap
    disturbance: DisturbanceSpec | None
    params: ModelParams
    ccfg: ControllerConfig
    step_ms: int
    ctrl_ms: int
    sample_ms: int
    end_s: float
    n_steps: int
    sumo_seed: int
    warnings: tuple[str, ...]


@dataclass
class DisturbanceRun:
    """The disturbance as it happens: its vehicle once departed, its profile once started."""

    vehicle: str
    start_s: float
    source: str
    vehicle_id: str | None = None
    profile: LeaderProfile | None = None
    left_s: float | None = None  # when its vehicle left the road (arrived)
    note: str = ""  # how ``first`` chose its vehicle (when it passed over the front ones)


@dataclass
class LoopResult:
    complete: bool = False
    error: str | None = None
    end_reason: str = "error"  # end | network_empty | interrupted | error
    t_end: float = 0.0
    emptied_s: float | None = None
    first_arrival_s: float | None = None
    disturbance: DisturbanceRun | None = None
    events: Any = None  # sumo.events.EventPlayer of the scenario's scripted lane changes
