"""``--policy oracle`` in SUMO: a centralised upper reference, not a deployable policy.

Each control round the SUMO controller hands the oracle the whole measured lane sequence (the
types in road order and the measured front-to-front spacings, which decide the communication
range checks) and the operating speed v_e of ``OracleVe``; the oracle answers with
``platoonctl.core.oracle.solve_oracle``'s exact optimum of the episode objective on that
sequence (``reward_terms`` with ``MetricConfig.stability_scale``, baseline PS2, the run's
topology settings) under the run's model profile: the ``sumo`` profile under ``--dynamics
sumo``, the paper's model under ``--dynamics paper``, or ``run --model``'s.  No decentralised
policy sees more, so the oracle's SUMO run shows what any join/leave policy could gain there.

v_e (``OracleVe``): the objective is a property of an equilibrium at one speed, so the oracle
evaluates it at the measured mean speed of the road, on the profile's v_e grid (the nearest
grid point; the grid's ends outside it).  Far from equilibrium (the speed SD over the road
above ``settled_sd_mps``: a disturbance, a queue, a start from standstill) the mean speed is
no equilibrium speed, so v_e holds its last settled value; until the road first settles it
follows the mean (nothing better is known yet).  A hysteresis keeps v_e from flickering
between two grid points when the mean sits near their midpoint.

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
from platoonctl.core.topology import Scheme, TopologyConfig
from platoonctl.errors import PolicyError

#: the oracle's name in ``run --policy`` and the experiment grids (= policy.base.ORACLE; this
#: leaf does not import base, which imports it only when the oracle is asked for)
ORACLE = "oracle"


@dataclass(frozen=True)
class OracleVe:
    """The oracle's v_e from the measured speeds of the road (see the module docstring).

    ``grid``: the profile's v_e grid [m/s], increasing; ``settled_sd_mps``: the largest speed
    SD over the road [m/s] at which it counts as near equilibrium; ``hysteresis``: v_e moves
    to a new grid point only once the mean is more than (0.5 + hysteresis) x the distance
    between the two points away from the current one (0 = plain nearest point)."""

    grid: tuple[float, ...]
    settled_sd_mps: float = 0.5
    hysteresis: float = 0.25

    def __post_init__(self) -> None:
        g = np.asarray(self.grid, dtype=np.float64)
        if g.ndim != 1 or g.size < 1 or not np.all(np.isfinite(g)) or np.any(np.diff(g) <= 0):
            raise ValueError("oracle v_e grid: must be increasing finite speeds")
        if not (np.isfinite(self.settled_sd_mps) and self.settled_sd_mps >= 0):
            raise ValueError(f"oracle settled_sd_mps: must be >= 0, got {self.settled_sd_mps!r}")
        if not (np.isfinite(self.hysteresis) and 0 <= self.hysteresis < 0.5):
            raise ValueError(f"oracle hysteresis: must be in [0, 0.5), got {self.hysteresis!r}")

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

    def next(self, speed: NDArray[np.float64], current: float | None,
             settled_before: bool) -> tuple[float, bool]:
        """(v_e for this round, whether the road is near equilibrium now).

        ``current``: the last round's v_e (None: the first round); ``settled_before``: the
        road has been near equilibrium in some earlier round."""
        n = len(speed)
        mean = float(speed.sum()) / n
        dev = speed - mean
        # SD <= settled_sd_mps, without np.std's overhead (this runs every control round)
        settled = float(dev @ dev) <= n * self.settled_sd_mps * self.settled_sd_mps
        if current is not None and settled_before and not settled:
            return current, False  # far from equilibrium: hold the last settled v_e
        new = self.snap(mean)
        if current is not None and new != current and (
                abs(mean - current) <= (0.5 + self.hysteresis) * abs(new - current)):
            return current, settled  # near the midpoint of two grid points: no flicker
        return new, settled

    def describe(self) -> str:
        lo, hi = self.grid[0], self.grid[-1]
        return (f"the measured mean speed of the road, snapped to the profile's v_e grid "
                f"({lo:g}-{hi:g} m/s, {len(self.grid)} points; clipped to its ends), with a "
                f"hysteresis of {self.hysteresis:g} grid steps; held at its last value while "
                f"the speed SD over the road exceeds {self.settled_sd_mps:g} m/s (far from "
                "equilibrium), following the mean until the road first settles")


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
                "settled_sd_mps": self.rule.settled_sd_mps,
                "hysteresis_grid_steps": self.rule.hysteresis}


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
