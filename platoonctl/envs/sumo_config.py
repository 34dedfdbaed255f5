"""What defines a SUMO training task: the scenario set, the decision rounds, the reward's window
and the episode draws (scenario, type order, SUMO seed, disturbance).  Pure (no libsumo).

An episode is one ``Draw``.  Its decision rounds are ``rounds`` windows of ``round_s`` seconds
that end at the run's end (the first decision at ``end - rounds * round_s``; before it the
vehicles drive under ``fallback``, the warm-up).  Bundled paper scenarios (a ``scenario.json``
with a ``spec``) are redrawn per type seed (``platoonctl.sumo.scenario.write_scenario``, as
``experiment disturbance`` does); any other scenario keeps its own vehicles and types
(``type_map``), only its SUMO seed and disturbance are drawn.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core.analytic_metrics import RewardConfig
from platoonctl.core.observation import check_version
from platoonctl.experiments.stats import replication_seeds

#: the dynamics a SUMO env runs (the controller's)
DYNAMICS = ("sumo", "paper")
#: training / validation / evaluation draws of one master seed: SeedSequence([seed, stream])
TRAIN_STREAM, VAL_STREAM = 0x5A, 0x5B


@dataclass(frozen=True)
class SumoEnvConfig:
    """Frozen, validated; saved with every result (``to_json``)."""

    #: scenarios (a .sumocfg, its folder or a bundled name); an episode draws one uniformly
    scenarios: tuple[str, ...] = ("paper_p20",)
    dynamics: str = "sumo"
    type_map: str = ""  # as ``run --type-map`` ("" = the scenario's platoonctl.type params)
    unmapped: str = "error"  # as ``run --unmapped``
    rounds: int = 4  # K decision rounds per episode
    round_s: float = 150.0  # length of one decision round [s] (the reward's window)
    end_s: float | None = None  # run end [s]; None = the scenario's
    control_interval_s: float = 0.1  # the controller's period [s], as ``run``
    sample_interval_s: float = 0.1  # the reward's samples [s] (a multiple of the step)
    #: the policy of C vehicles that have not decided yet (warm-up, vehicles that entered
    #: since the last round): a name ``run --policy`` takes or a policy file
    fallback: str = "ps2"
    obs_version: int = 1  # the observation the agents get (11 fields, or 16 for version 2)
    exclude_k: int = 3  # the speed SD drops the leader and its first k followers (issue 26)
    #: the speed SD integral starts at the disturbance (issue 26's measure); False: at the
    #: first decision (formation transients count too)
    sd_from_disturbance: bool = True
    reward: RewardConfig = field(default_factory=RewardConfig)
    #: type orders of a paper scenario: replications 0..n_orders-1 of ``master_seed``
    #: (``experiments.stats.replication_seeds``: type seed and SUMO seed); None = a new
    #: replication per episode
    n_orders: int | None = 8
    master_seed: int = 303
    #: disturbance deceleration drawn per episode from this range [m/s^2]; None = the run's 1.0
    decel_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ValueError("scenarios: give at least one")
        object.__setattr__(self, "scenarios", tuple(str(s) for s in self.scenarios))
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics: must be sumo or paper, got {self.dynamics!r}")
        for k in ("rounds",):
            if int(getattr(self, k)) != getattr(self, k) or getattr(self, k) < 1:
                raise ValueError(f"{k}: must be an integer >= 1, got {getattr(self, k)!r}")
        for k in ("round_s", "control_interval_s", "sample_interval_s"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be > 0 s, got {v!r}")
        if self.end_s is not None and not self.end_s > self.rounds * self.round_s:
            raise ValueError(f"end: {self.end_s:g} s leaves no room for {self.rounds} rounds "
                             f"of {self.round_s:g} s")
        if self.n_orders is not None and self.n_orders < 1:
            raise ValueError(f"n_orders: must be >= 1, got {self.n_orders!r}")
        if self.exclude_k < 0 or self.master_seed < 0:
            raise ValueError("exclude_k / master_seed: must be >= 0")
        if self.decel_range is not None:
            lo, hi = self.decel_range
            if not 0 < lo <= hi:
                raise ValueError(f"decel_range: need 0 < lo <= hi, got {self.decel_range!r}")
        check_version(self.obs_version)

    def with_(self, **kw: Any) -> SumoEnvConfig:
        return replace(self, **kw)

    def to_json(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> SumoEnvConfig:
        d = dict(d)
        d["reward"] = RewardConfig(**d.get("reward", {}))
        d["scenarios"] = tuple(d.get("scenarios", ()))
        if d.get("decel_range") is not None:
            d["decel_range"] = tuple(d["decel_range"])
        return cls(**d)


@dataclass(frozen=True)
class Draw:
    """One episode: the scenario, its type order (a paper scenario's type seed; None = as it
    is), the SUMO seed and the disturbance's deceleration [m/s^2] (None = the run's)."""

    scenario: str
    type_seed: int | None
    sumo_seed: int
    decel: float | None = None

    def key(self, cfg: SumoEnvConfig) -> str:
        """Hash of everything a run of this draw depends on (the baseline cache's key)."""
        blob = json.dumps({"draw": asdict(self), "cfg": cfg.to_json()}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]


def draw_episode(rng: np.random.Generator, cfg: SumoEnvConfig) -> Draw:
    """The next episode of a stream (``rng``): a scenario, a replication (type order + SUMO
    seed), a deceleration."""
    scen = cfg.scenarios[int(rng.integers(len(cfg.scenarios)))]
    rep = int(rng.integers(cfg.n_orders if cfg.n_orders is not None else 10**6))
    type_seed, sumo_seed = replication_seeds(cfg.master_seed, rep)
    decel = None
    if cfg.decel_range is not None:
        decel = float(np.round(rng.uniform(*cfg.decel_range), 3))
    return Draw(scen, type_seed if is_paper_scenario(scen) else None, sumo_seed, decel)


def scenario_path(spec: str) -> Path:
    """A scenario as ``run`` takes it: a path, or a bundled name."""
    from platoonctl.resources import scenario_arg

    return scenario_arg(spec)


def is_paper_scenario(spec: str) -> bool:
    """A scenario made by ``write_scenario`` (scenario.json with a spec): redrawn per type seed."""
    p = scenario_path(spec)
    meta = (p if p.is_dir() else p.parent) / "scenario.json"
    try:
        return "spec" in json.loads(meta.read_text())
    except (OSError, ValueError, TypeError):
        return False
