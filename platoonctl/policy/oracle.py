"""``--policy oracle`` in SUMO: a centralised upper reference, not a deployable policy.

Each control round the SUMO controller hands the oracle the whole measured lane sequence (the
types in road order and the measured front-to-front spacings, which decide the communication
range checks) and the operating speed v_e of ``OracleVe``; the oracle answers with
``platoonctl.core.oracle.solve_oracle``'s exact optimum of the episode objective on that
sequence (``reward_terms`` with ``MetricConfig.stability_scale``, baseline PS2, the run's
topology settings) under the run's model profile: the ``sumo`` profile under ``--dynamics
sumo``, the paper's model under ``--dynamics paper``, or ``run --model``'s.  No decentralised
policy sees more, so the oracle's SUMO run shows what any join/leave policy could gain there.

v_e (``OracleVe``): the objective is a property of an equilibrium at one speed; the oracle is
told the v_e a contextual policy is told (``core.speeds.OperatingSpeed``: the front vehicle's
speed, the speed a single-lane string settles to, a new value once the front has held it for
30 s, so neither the formation transient nor a disturbance moves it), on the profile's grid.

Cost: one ``solve_oracle`` call (a few ms for 10-1000 vehicles) per *distinct* input; the
controller re-solves only when the road order (types), the range checks or v_e change
(``PlatoonController._oracle_round``).

A leaf of the policy package: it imports only the core (policy/base.py names it).
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.analytic_metrics import MetricConfig, RewardConfig
from platoonctl.core.models import ModelParams
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.profile import ModelProfile, resolve_profile
from platoonctl.core.speeds import V_E_HOLD_S
from platoonctl.core.topology import Scheme, TopologyConfig
from platoonctl.errors import PolicyError

#: the oracle's name in ``run --policy`` and the experiment grids (= policy.base.ORACLE; this
#: leaf does not import base, which imports it only when the oracle is asked for)
ORACLE = "oracle"


@dataclass(frozen=True)
class OracleVe:
    """The oracle's v_e grid: the profile's; the value on it is the controller's told v_e
    (``core.speeds.OperatingSpeed``, the same rule as a contextual policy's: the front
    vehicle's speed, a new value once held for its hold time).

    ``grid``: the profile's v_e grid [m/s], increasing."""

    grid: tuple[float, ...]

    def __post_init__(self) -> None:
        g = np.asarray(self.grid, dtype=np.float64)
        if g.ndim != 1 or g.size < 1 or not np.all(np.isfinite(g)) or np.any(np.diff(g) <= 0):
            raise ValueError("oracle v_e grid: must be increasing finite speeds")

    def snap(self, v: float) -> float:
        """The grid point nearest to ``v`` (the grid's ends outside it; the lower one of a
        tie).  Pure Python: it runs every control round."""
        g = self.grid
        i = bisect_left(g, v)
        if i == 0:
            return float(g[0])
        if i == len(g):
            return float(g[-1])
        return float(g[i] if g[i] - v < v - g[i - 1] else g[i - 1])

    def describe(self) -> str:
        lo, hi = self.grid[0], self.grid[-1]
        return (f"the front vehicle's speed snapped to the profile's v_e grid ({lo:g}-{hi:g} "
                f"m/s, {len(self.grid)} points; clipped to its ends), a new value taken once "
                f"the front vehicle has held it for {V_E_HOLD_S:g} s (core.speeds."
                "OperatingSpeed, as told to a contextual policy)")


@dataclass(frozen=True)
class SequenceOracle:
    """The oracle as a SUMO policy: it decides on the whole sequence (``actions``), not on
    per-vehicle observations, so the controller calls it in its own round
    (``PlatoonController._oracle_round``); ``act`` refuses."""

    profile: ModelProfile
    model_given: str  # the profile as the run named it: "sumo", "paper" or a file name
    params: ModelParams = field(default_factory=ModelParams)
    reward: RewardConfig = field(default_factory=RewardConfig)
    ve_rule: OracleVe | None = None  # None = OracleVe on the profile's grid
    name: str = ORACLE
    scheme: Scheme = Scheme.PS2  # the oracle chooses joins under PS2's rules (PS1 included)
    obs_version: int = 1
    deterministic: bool = True  # a function of (types, range checks, v_e)
    path: None = None
    identity: None = None
    trained_on: None = None

    def __post_init__(self) -> None:
        if self.ve_rule is None:
            object.__setattr__(self, "ve_rule", OracleVe(tuple(self.profile.v_e)))

    @property
    def label(self) -> str:
        return self.name

    @property
    def rule(self) -> OracleVe:
        assert self.ve_rule is not None  # set in __post_init__
        return self.ve_rule

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        raise PolicyError("policy oracle: it decides on the whole lane sequence (a centralised "
                          "reference), not on per-vehicle observations; only the SUMO "
                          "controller's oracle round can run it")

    def metric_config(self, v_e: float) -> MetricConfig:
        """The objective's metric configuration at v_e (the run's model parameters and
        profile)."""
        return MetricConfig(v_e=float(v_e), params=self.params, profile=self.profile)

    def actions(self, types: NDArray[np.int8], spacing_m: NDArray[np.float64],
                topo_cfg: TopologyConfig, v_e: float) -> NDArray[np.int8]:
        """The exact optimum's join actions (road order) of one sequence: ``solve_oracle``
        with the measured spacings for the range checks."""
        res = solve_oracle(types, topo_cfg, self.metric_config(v_e), self.reward,
                           spacing_m=spacing_m)
        return np.asarray(res.actions, dtype=np.int8)

    def record(self) -> dict:
        """What a run's summary records about the oracle (static part)."""
        return {"objective": "the exact optimum over the join decisions of the measured lane "
                             "sequence of w1 r_cap + w2 r_stab + w3 r_pen (reward_terms, "
                             "stability scale MetricConfig.stability_scale, baseline PS2), "
                             "capacity and G_h of the model profile at v_e; re-solved every "
                             "control round whose sequence, range checks or v_e changed",
                "centralised": True,
                "model_profile": self.profile.record(self.model_given),
                "profile_dynamics": "paper" if self.profile.analytic else "sumo",
                "reward": asdict(self.reward),
                "v_e_rule": self.rule.describe(),
                "v_e_grid_mps": [self.rule.grid[0], self.rule.grid[-1], len(self.rule.grid)],
                "v_e_hold_s": V_E_HOLD_S}


def oracle_policy(dynamics: str | None, model: str | None = None,
                  params: ModelParams | None = None) -> SequenceOracle:
    """The oracle of a run: the model profile ``model`` (paper | sumo | a profile file) or,
    if None, the one that describes ``dynamics`` (sumo -> ``sumo``, paper -> the paper's
    model; None = sumo, run's default).  A profile that cannot be used: ProfileError (one
    line, exit 2)."""
    given = model if model is not None else ("paper" if dynamics == "paper" else "sumo")
    prof = resolve_profile(given, params)
    return SequenceOracle(prof, given if given in ("paper", "sumo") else Path(given).name,
                          params or ModelParams())
