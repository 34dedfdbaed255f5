"""The disturbance experiment's design: its configuration, the runs of its grid (which
scenario, seeds and policy each replication uses, and the identity a run is stored under), and
the paper's reference numbers its figures and tables are compared with.

A leaf of the disturbance modules: ``disturbance`` (the tasks and the grid driver),
``dist_tables``, ``dist_plots``, ``dist_predict`` and ``orders`` import it, it imports none of
them.  See ``disturbance`` for what a replication is and how a run's identity is used.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.experiments.common import file_sha256
from platoonctl.experiments.stats import replication_seeds

#: the grid's strategies; ``oracle`` is the centralised upper reference (policy/oracle.py):
#: each control round the exact optimum of the objective on the measured lane sequence
STRATEGIES = ("drl", "ps2", "ps1", "none", "oracle")
IDENTITY_VERSION = 3  # 3: the policy by its whole content (policy_identity), not one file
#: time-series figures: (column in timeseries, file stem, axis label)
SERIES = (
    ("ttci_mean", "ttci_mean", "average TTCI [1/s]"),
    ("ttci_max", "ttci_max", "maximum TTCI [1/s]"),
    ("speed_sd", "speed_sd", "speed SD over vehicles [m/s]"),
    ("fuel_mL_s_mean", "fuel", "average fuel rate per vehicle [mL/s]"),
    ("co2_mg_s_mean", "co2", "average CO2 rate per vehicle [mg/s]"),
    ("nox_mg_s_mean", "nox", "average NOx rate per vehicle [mg/s]"),
)
#: peak-table rows: (column, label, paper's DRL-vs-PS1 %, paper's DRL-vs-PS2 %) (SPEC §8;
#: the paper reports them at P_CAV = 0.1)
PEAKS = (
    ("ttci_mean", "peak average TTCI [1/s]", -52.95, -23.21),
    ("ttci_max", "peak maximum TTCI [1/s]", None, None),
    ("speed_sd", "peak speed SD [m/s]", -38.60, -11.97),
    ("fuel_mL_s_mean", "peak average fuel [mL/s]", -1.90, -0.37),
    ("co2_mg_s_mean", "peak average CO2 [mg/s]", -1.2, None),
    ("nox_mg_s_mean", "peak average NOx [mg/s]", -7.1, -2.1),
)
#: the paper's PS1 recovery times by penetration [s]
PAPER_PS1_RECOVERY_S = {0.1: 300.0, 0.2: 265.0, 0.3: 240.0, 0.4: 190.0}
#: heatmaps and curves start this long before the disturbance [s]
HEAT_BEFORE_S = 30.0


@dataclass(frozen=True)
class DriverConfig:
    """Human drivers (the IDM vTypes): ``human`` = imperfect, ``paper`` = deterministic.

    The fields hold the noise the runs use, and so what the summary's ``config.drivers``
    records: under ``paper`` no sigma is written, speedDev is 0 and there is no driver-state
    device, whatever the human-driver options said (sigma and awareness None, speed_dev 0);
    under ``own`` the user's vTypes run as written (all three None: nothing added)."""

    mode: str = "human"  # human | paper | own (a user's traffic: its vTypes as written)
    sigma: float | None = 0.5  # SUMO sigma (written; SUMO 1.28's IDM ignores it, measured)
    speed_dev: float | None = 0.1  # SUMO speedDev: desired-speed spread (passenger default) [-]
    awareness: float | None = 0.9  # SUMO driver-state device awareness; errors scale with 1 - it

    def __post_init__(self) -> None:
        if self.mode not in ("human", "paper", "own"):
            raise ValueError(f"drivers: must be human, paper or own, got {self.mode!r}")
        if self.mode in ("paper", "own"):  # platoonctl adds no noise: none to record
            # paper: speedDev 0 written, no sigma, no driver-state device; own: the user's
            # vTypes as written (whatever noise they carry is theirs, in the scenario)
            used = (None, 0.0, None) if self.mode == "paper" else (None, None, None)
            for name, value in zip(("sigma", "speed_dev", "awareness"), used, strict=True):
                object.__setattr__(self, name, value)
            return
        if self.sigma is None or self.speed_dev is None or self.awareness is None:
            raise ValueError("human drivers need sigma, speed_dev and awareness")
        if not (self.sigma >= 0 and self.sigma <= 1):
            raise ValueError(f"human-sigma: must be in [0, 1], got {self.sigma}")
        if not (self.speed_dev >= 0 and self.speed_dev < 1):
            raise ValueError(f"human-speed-dev: must be in [0, 1), got {self.speed_dev}")
        if not (0 < self.awareness <= 1):
            raise ValueError(f"human-awareness: must be in (0, 1], got {self.awareness}")

    def scenario_kwargs(self) -> dict[str, float]:
        if self.mode in ("paper", "own") or self.sigma is None or self.speed_dev is None \
                or self.awareness is None:
            return {}
        return {"human_sigma": self.sigma, "human_speed_dev": self.speed_dev,
                "human_awareness": self.awareness}


@dataclass(frozen=True)
class DisturbanceConfig:
    dynamics: tuple[str, ...] = ("sumo",)
    penetrations: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4)
    policies: tuple[str, ...] = ("drl", "ps2", "ps1")
    policy_file: str | None = None
    #: (dynamics, policy file) where a dynamics runs another policy than ``policy_file``
    #: (``drl``: each dynamics its own generalist, drl-sumo / drl-paper)
    policy_by_dynamics: tuple[tuple[str, str], ...] = ()
    #: the model profile of the oracle's objective under the sumo dynamics: paper | sumo | a
    #: profile file (None = sumo); under the paper dynamics it is always the paper's model
    model: str | None = None
    scenarios_dir: str = "sumo_scenarios"
    replications: int = 10
    drivers: DriverConfig = field(default_factory=DriverConfig)
    end_s: float | None = None  # simulation end [s]; None = the scenario's
    warmup_s: float | None = None  # disturbance start [s]; None = the scenario's
    seed: int = 0  # master seed of the replications' type orders and SUMO seeds
    exclude_k: int = 3  # leader-excluded metrics drop the leader and its first k followers
    v_recovery: float = V_E_DEFAULT_MS  # the paper's scenarios: steady at v_e [m/s]
    recovery_tol: float = 0.1  # [m/s]
    sample_interval_s: float = 0.1  # the runs' sample interval [s]
    plot_dt_s: float = 0.1  # resolution of the plotted time series [s]
    heat_dt_s: float = 1.0  # resolution of the speed heatmaps [s]
    #: a user's traffic (``sumo.traffic.traffic_of``): every replication is its vTypes in
    #: their demand shares instead of the bundled paper_pXX scenarios; None = the bundled
    traffic: dict | None = None

    def __post_init__(self) -> None:
        for d in self.dynamics:
            if d not in ("sumo", "paper"):
                raise ValueError(f"dynamics: must be sumo or paper, got {d!r}")
        for p in self.penetrations:
            if not (0 <= p <= 0.5):
                raise ValueError(f"penetrations: P_CAV must be in [0, 0.5], got {p}")
        for s in self.policies:
            if s not in STRATEGIES:
                raise ValueError(f"policies: unknown {s!r} (choose from {', '.join(STRATEGIES)})")
        if "drl" in self.policies and not self.policy_file:
            raise ValueError("policy_file: needed for the drl strategy")
        for d, _f in self.policy_by_dynamics:
            if d not in self.dynamics:
                raise ValueError(f"policy_by_dynamics: {d!r} is not one of the dynamics")
        if self.end_s is not None and not self.end_s > 0:
            raise ValueError(f"end: must be > 0 s, got {self.end_s}")
        if self.warmup_s is not None and not self.warmup_s > 0:
            raise ValueError(f"warmup: must be > 0 s, got {self.warmup_s}")
        if not 1 <= self.replications <= 1000:
            raise ValueError(f"replications: must be in [1, 1000], got {self.replications}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if self.exclude_k < 0:
            raise ValueError(f"exclude-k: must be >= 0, got {self.exclude_k}")
        if not (self.plot_dt_s > 0 and self.heat_dt_s > 0 and self.recovery_tol > 0
                and self.sample_interval_s > 0):
            raise ValueError("sample_interval_s/plot_dt_s/heat_dt_s/recovery_tol: must be > 0")


def scenario_name(p_cav: float) -> str:
    return f"paper_p{round(p_cav * 100):02d}"


def scenario_file(scen_dir: str | Path, p_cav: float) -> Path:
    return Path(scen_dir) / scenario_name(p_cav) / "scenario.sumocfg"


def dir_sha256(d: Path) -> str:
    """Content hash of a scenario directory (every regular file, sorted by name)."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(d).iterdir() if p.is_file()):
        h.update(f.name.encode())
        h.update(file_sha256(f).encode())
    return h.hexdigest()


def base_spec(cfg: DisturbanceConfig, p: float) -> tuple[dict[str, Any], str]:
    """The shipped scenario's spec (its scenario.json) and its directory's content hash."""
    scen = scenario_file(cfg.scenarios_dir, p)
    meta = scen.parent / "scenario.json"
    if not scen.is_file():
        raise ValueError(f"scenarios: {scen} not found (make it with tools/make_scenario.py)")
    if not meta.is_file():
        raise ValueError(f"scenarios: {meta} not found (replications regenerate the scenario "
                         "from the spec in it; make it with tools/make_scenario.py)")
    try:
        spec = dict(json.loads(meta.read_text())["spec"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"scenarios: {meta}: no readable spec ({exc})") from None
    return spec, dir_sha256(scen.parent)


def run_identity(cfg: DisturbanceConfig, dyn: str, p: float, rep: int, pol: str,
                 spec0: dict[str, Any], scen_sha: str, pol_id: str | None,
                 env: dict[str, Any]) -> dict[str, Any]:
    """Everything a SUMO run's outputs depend on (hashed into its directory name)."""
    type_seed, sumo_seed = replication_seeds(cfg.seed, rep)
    spec = dict(spec0, seed=type_seed, sumo_seed=sumo_seed)
    if cfg.warmup_s is not None:
        spec["disturbance_start_s"] = cfg.warmup_s
    if cfg.end_s is not None:
        spec["end_s"] = cfg.end_s
    extra = {"traffic": cfg.traffic} if cfg.traffic is not None else {}
    return {
        **extra, "version": IDENTITY_VERSION, "scenario_spec": spec,
        "drivers": cfg.drivers.scenario_kwargs(), "base_scenario_sha256": scen_sha,
        "policy": pol, "policy_identity": pol_id, "dynamics": dyn, "sumo_seed": sumo_seed,
        "end_s": float(spec["end_s"]), "disturbance_start_s": float(spec["disturbance_start_s"]),
        "sample_interval_s": cfg.sample_interval_s, "v_recovery": cfg.v_recovery, **env,
    }


def policy_for(cfg: DisturbanceConfig, dyn: str) -> str | None:
    """The DRL policy file the runs of one dynamics use."""
    return dict(cfg.policy_by_dynamics).get(dyn, cfg.policy_file)


def oracle_model(cfg: DisturbanceConfig, dyn: str) -> str:
    """The model profile (as ``run --model`` takes it) of the oracle's runs of one dynamics:
    the paper's model under the paper dynamics, ``cfg.model`` (default sumo) under sumo."""
    return "paper" if dyn == "paper" else (cfg.model or "sumo")


def design_text(cfg: DisturbanceConfig) -> str:
    d = cfg.drivers
    if d.mode == "paper":
        drv = ("deterministic drivers (the paper's setting: speedDev 0, no sigma written, no "
               "driver-state device)")
    elif d.mode == "own":
        drv = "the scenario's own drivers (its vTypes as written; no noise added)"
    else:
        drv = (f"imperfect human drivers on the IDM vTypes (speedDev {d.speed_dev:g}, SUMO "
               f"driver-state awareness {d.awareness:g}, sigma {d.sigma:g})")
    return (
        f"R = {cfg.replications} replications per point, each with its own type-order draw "
        f"and SUMO seed (master seed {cfg.seed}), shared by the strategies (paired); {drv}. "
        "Mean ± half-width of the 95 % Student-t CI over replications; DRL vs reference: "
        "paired differences by replication, t CI, two-sided paired t-test (p < 0.05 = "
        f"significant). 'excl.' = leader and its first {cfg.exclude_k} followers excluded; "
        "'int' = integrated over [disturbance start, end of run]."
    )


def default_scenarios_dir() -> Path:
    """The bundled scenarios (platoonctl.resources: any working directory)."""
    from platoonctl.resources import scenarios_dir

    return scenarios_dir()
