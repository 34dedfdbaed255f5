"""The experiments' faults: platoon integrity under V2V message loss (issue 7), loss rate x
{DRL, PS2, PS1}.

Two halves, each a grid of executor tasks (cached under OUT/cache/, resumable):

- **analytic** (the paper's model, SPEC §6): ``sequences`` random sequences of ``n_veh``
  vehicles at P_CAV = P_CHV = p_cav, P_AV = P_HV = 0.5 - p_cav, the same sequences at every
  point.  Each strategy acts for ``rounds`` control intervals under the faults (every interval
  a fresh draw; Gilbert-Elliott state carried over); the metrics are those of the last
  interval's topology: capacity, G_h, platoon statistics, share of C vehicles in platoons and
  the reward against fault-free PS2 on the same sequence.
- **sumo**: one SUMO run (``sumo.runner.run``) per point of the disturbance scenario at p_cav (default
  sumo_scenarios/paper_p30, 100 vehicles): peak average / maximum TTCI and speed SD after the
  leader's disturbance, collisions, emergency brakings, recovery, and the fault counters.

Loss is Bernoulli per link and interval, or bursty with ``burst_length`` > 0: a Gilbert-Elliott
chain with a lossless good state, a fully lossy bad state, mean burst length ``burst_length``
intervals and the same long-run loss rate.

Outputs in OUT/faults/: analytic.csv, sumo.csv, faults.png, summary.json (config, timings,
headline: each metric at the largest loss relative to loss 0 per strategy).
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.core import RewardConfig, TopologyConfig, reward_terms
from platoonctl.core.faults import FaultConfig, FaultProcess, faulted_topology
from platoonctl.core.sampling import Penetration, sample_types
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.topology import build_topology
from platoonctl.experiments import bridge
from platoonctl.experiments.common import (
    ANALYTIC_CODE,
    COLORS,
    LABELS,
    STYLES,
    code_sha256,
    environment,
    identity_key,
    metric_from,
    pyplot,
    save_fig,
    sumo_versions,
    write_csv,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, run_tasks
from platoonctl.policy.identity import policy_identity

STRATEGIES = ("drl", "ps2", "ps1")
ANALYTIC_FN = "platoonctl.experiments.faults:analytic_point"
SUMO_FN = "platoonctl.experiments.faults:sumo_point"
ANALYTIC_METRICS = ("capacity", "gh", "reward", "n_platoons", "mean_size", "max_size",
                    "c_in_platoon")
DEFAULT_ROUNDS = 4


@dataclass(frozen=True)
class FaultsExperimentConfig:
    losses: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)  # mean message loss [-]
    policies: tuple[str, ...] = STRATEGIES
    policy_file: str | None = None
    p_cav: float = 0.3  # P_CAV = P_CHV [-]
    burst_length: float = 0.0  # mean loss burst [control intervals]; 0 = Bernoulli
    sensor_dropout: float = 0.0  # applied at every point [-]
    latency: int = 0  # [control intervals], applied at every point
    fault_seed: int = 0
    # analytic half
    analytic: bool = True
    sequences: int = 200
    n_veh: int = 1000
    rounds: int | None = None  # None = the DRL policy's, else 4
    v_e: float = V_E_DEFAULT_MS  # [m/s]
    seed: int = 0
    # SUMO half
    sumo: bool = True
    scenario: str = ""  # .sumocfg; "" = the bundled paper_pXX (platoonctl.resources)
    dynamics: str = "sumo"
    end_s: float | None = None  # None = the scenario's
    disturbance_start_s: float | None = None  # None = the scenario's
    sumo_seed: int = 0

    def __post_init__(self) -> None:
        if not self.losses:
            raise ValueError("losses: empty")
        for x in self.losses:
            if not 0.0 <= x < 1.0:
                raise ValueError(f"losses: each must be in [0, 1), got {x}")
        for s in self.policies:
            if s not in STRATEGIES:
                raise ValueError(f"policies: unknown {s!r} (choose from {', '.join(STRATEGIES)})")
        if "drl" in self.policies and not self.policy_file:
            raise ValueError("policy_file: needed for the drl strategy")
        if not 0.0 <= self.p_cav <= 0.5:
            raise ValueError(f"p_cav: must be in [0, 0.5], got {self.p_cav}")
        if not (np.isfinite(self.burst_length) and (self.burst_length == 0
                                                    or self.burst_length >= 1)):
            raise ValueError(f"burst_length: must be 0 or >= 1 interval, got {self.burst_length}")
        for k in ("sequences", "n_veh"):
            if getattr(self, k) < 1:
                raise ValueError(f"{k}: must be >= 1")
        if self.rounds is not None and self.rounds < 1:
            raise ValueError(f"rounds: must be >= 1, got {self.rounds}")
        if self.dynamics not in ("sumo", "paper"):
            raise ValueError(f"dynamics: must be sumo or paper, got {self.dynamics!r}")
        if self.end_s is not None and not self.end_s > 0:
            raise ValueError(f"end: must be > 0 s, got {self.end_s}")
        self.fault(self.losses[-1])  # validates sensor_dropout, latency, burst feasibility

    def fault(self, loss: float) -> FaultConfig:
        """The fault config of one grid point (same long-run loss, Bernoulli or bursty)."""
        common = {"v2v_latency": self.latency, "sensor_dropout": self.sensor_dropout,
                  "seed": self.fault_seed}
        if self.burst_length == 0 or loss == 0:
            return FaultConfig(v2v_loss=loss, **common)
        p_bg = 1.0 / self.burst_length
        p_gb = loss * p_bg / (1.0 - loss)  # stationary P(bad) = loss
        if p_gb > 1.0:
            raise ValueError(f"burst_length: {self.burst_length} too short for loss {loss} "
                             "(needs p_good_to_bad > 1)")
        return FaultConfig(v2v_loss=0.0, p_good_to_bad=p_gb, p_bad_to_good=p_bg, loss_bad=1.0,
                           **common)


# --------------------------------------------------------------------------- analytic task


def _types(c: dict[str, Any]) -> np.ndarray:
    rng = np.random.default_rng([c["seed"], 0])
    p = float(c["p_cav"])
    return sample_types(rng, c["sequences"], c["n_veh"], Penetration(p, p, 0.5 - p, 0.5 - p))


def _rule_topology(t, scheme: str, fc: FaultConfig, rounds: int, seed: int, v_e: float):
    topo_cfg = TopologyConfig(scheme=scheme)
    if not fc.enabled:
        return build_topology(t, None, topo_cfg, v_e=v_e)
    proc = FaultProcess(fc, np.random.default_rng([seed, 1, fc.seed]))
    topo = None
    for _ in range(rounds):  # every interval a new draw; the burst state carries over
        topo = faulted_topology(t, None, topo_cfg, proc.draw(t.shape), v_e=v_e)
    return topo


def analytic_point(c: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one (loss, strategy) point of the analytic half."""
    from platoonctl.train.env import topology_metrics

    t = _types(c)
    fc = FaultConfig(**c["fault"])
    mcfg = metric_from(c["v_e"])
    seed = int(c["seed"])
    if c["policy"] == "drl":
        vals = drl_point(t, c["policy_file"], fc, c["rounds"], seed, c["v_e"])
    else:
        topo = _rule_topology(t, c["policy"], fc, c["rounds"], seed, c["v_e"])
        m = topology_metrics(topo, mcfg)
        base = topology_metrics(build_topology(t, None, TopologyConfig(), v_e=c["v_e"]),
                                mcfg)
        r = reward_terms(m.capacity, m.gh, base.capacity, base.gh, RewardConfig(),
                         scale=mcfg.stability_scale(base.gh)).reward
        is_c = t <= 1
        c_in = (topo.in_platoon & is_c).sum(axis=1) / np.maximum(is_c.sum(axis=1), 1)
        vals = {"capacity": m.capacity, "gh": m.gh, "reward": r, "n_platoons": m.n_platoons,
                "mean_size": m.mean_size, "max_size": m.max_size, "c_in_platoon": c_in}
    out: dict[str, Any] = {}
    for k, v in vals.items():
        v = np.asarray(v, dtype=np.float64)
        out[k] = float(np.mean(v))
        out[k + "_sd"] = float(np.std(v))
    return out


def drl_point(t, policy_file: str, fc: FaultConfig, rounds: int, seed: int,
              v_e: float) -> dict[str, np.ndarray]:
    """The DRL rolled out in the training env under the faults (the env's own per-round
    draws: evaluation under the training conditions); metrics of its last round."""
    from platoonctl.train.env import EnvConfig, TopoVecEnv

    policy = bridge._load_policy(policy_file, policy_identity(policy_file))
    E, N = t.shape
    env = TopoVecEnv(EnvConfig(n_episodes=E, n_vehicles=N, rounds=rounds, v_e=v_e,
                               faults=fc if fc.enabled else None,
                               obs_version=policy.obs_version), seed=seed)
    obs, info = env.reset(types=t)
    for _ in range(rounds):
        act = np.zeros((E, N), dtype=np.int8)
        m = env.agent_mask
        act[m] = policy.act(obs[m])
        obs, _r, _d, _tr, info = env.step(act)
    # own Z field of the last observation: > 0 iff in a platoon (own fields have no latency)
    in_p = obs[:, :, 1] > 0
    is_c = env.agent_mask
    return {"capacity": info["capacity"], "gh": info["gh"], "reward": info["reward"],
            "n_platoons": info["n_platoons"], "mean_size": info["mean_size"],
            "max_size": info["max_size"],
            "c_in_platoon": (in_p & is_c).sum(axis=1) / np.maximum(is_c.sum(axis=1), 1)}


# --------------------------------------------------------------------------- SUMO task


def _reusable(run_dir: Path, c: dict[str, Any]) -> bool:
    """A complete earlier run of exactly this policy and these run options?"""
    try:
        summ = json.loads((run_dir / "summary.json").read_text())
        args = json.loads((run_dir / "run_args.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(summ.get("complete")) and args == _run_args(c)


def _run_args(c: dict[str, Any]) -> list[str]:
    return [c["scenario"], c["policy_arg"], c["dynamics"], str(c["seed"]),
            c.get("policy_identity", ""), c.get("scenario_sha256", ""),
            json.dumps(c.get("sumo"), sort_keys=True), c.get("sim_code_sha256", ""),
            json.dumps(c["run"], sort_keys=True)]


def sumo_point(c: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one SUMO run (skipped if its complete run dir exists) -> its numbers."""
    final = Path(c["run_dir"])
    t0 = time.perf_counter()
    if not _reusable(final, c):
        part = final.with_name(final.name + ".partial")
        shutil.rmtree(part, ignore_errors=True)
        part.parent.mkdir(parents=True, exist_ok=True)
        bridge._run_sumo(c["scenario"], c["policy_arg"], c["dynamics"], c["seed"], part,
                         c["run"])
        (part / "run_args.json").write_text(json.dumps(_run_args(c)) + "\n")
        atomic.publish_dir(part, final, overwrite=True)
    s = json.loads((final / "summary.json").read_text())
    pk, whole = s["peaks_after_disturbance"], s["peaks_whole_run"]
    f = s.get("faults") or {}
    return {
        "peak_ttci_mean": pk["ttci_mean"], "peak_ttci_max": pk["ttci_max"],
        "peak_speed_sd": pk["speed_sd"], "peak_ttci_mean_whole": whole["ttci_mean"],
        "collisions": s["collisions"]["count"], "emergency_brakings":
            s["emergency_brakings"]["count"], "min_gap_m": s["min_gap_m"],
        "recovery_s": s["recovery"]["time_s"], "max_platoon": s["platoons"]["max_size"],
        "mean_n_platoons": s["means_whole_run"]["n_platoons"],
        "mean_platoon_size": s["means_whole_run"]["platoon_mean_size"],
        "dissolutions": f.get("dissolutions"), "blocked_joins": f.get("blocked_joins"),
        "links_lost": f.get("links_lost"), "demoted_vehicle_s": f.get("demoted_vehicle_s"),
        "fault_fallback_vehicle_s": f.get("fault_fallback_vehicle_s"),
        "simulated_s": s["simulated_until_s"], "sim_wall_s": time.perf_counter() - t0,
        # safety flags (summary.json safety: close gap, standstill, law override); one run
        # per (loss, strategy) cell, so the cell's count is 0 or 1
        "flagged": bool((s.get("safety") or {}).get("flagged")),
        "safety_flags": " ".join((s.get("safety") or {}).get("flags") or []),
        "run_dir": str(final),
    }


# --------------------------------------------------------------------------- shell


def _rounds(cfg: FaultsExperimentConfig) -> int:
    if cfg.rounds is not None:
        return cfg.rounds
    if "drl" in cfg.policies and cfg.policy_file:
        pf = cfg.policy_file
        return bridge.policy_rounds(bridge._load_policy(pf, Path(pf).stat().st_mtime_ns))
    return DEFAULT_ROUNDS


def default_scenario(p_cav: float) -> Path:
    from platoonctl.experiments.dist_design import scenario_file
    from platoonctl.resources import scenarios_dir

    return scenario_file(scenarios_dir(), p_cav)


def make_tasks(cfg: FaultsExperimentConfig, out_dir: Path) -> list[tuple[str, float, str, Task]]:
    items: list[tuple[str, float, str, Task]] = []
    rounds = _rounds(cfg) if cfg.analytic else DEFAULT_ROUNDS
    pol_sha = (policy_identity(cfg.policy_file) if cfg.policy_file and "drl" in cfg.policies
               else None)
    for loss in cfg.losses:
        fc = cfg.fault(loss)
        for pol in cfg.policies:
            if cfg.analytic:
                c = {"loss": loss, "policy": pol, "fault": fc.to_dict(), "p_cav": cfg.p_cav,
                     "sequences": cfg.sequences, "n_veh": cfg.n_veh, "rounds": rounds,
                     "v_e": cfg.v_e, "seed": cfg.seed,
                     "code_sha256": code_sha256(ANALYTIC_CODE + ("experiments/faults.py",))}
                if pol == "drl":
                    c["policy_file"] = str(Path(cfg.policy_file).resolve())
                    c["policy_identity"] = pol_sha
                items.append(("analytic", loss, pol, Task(ANALYTIC_FN, c)))
    if cfg.sumo:
        from platoonctl.experiments.dist_design import dir_sha256
        from platoonctl.experiments.disturbance import SIM_CODE

        scen = Path(cfg.scenario) if cfg.scenario else default_scenario(cfg.p_cav)
        if scen.is_dir():
            scen = scen / "scenario.sumocfg"
        if not scen.is_file():
            raise ValueError(f"scenario: {scen} not found (make it with tools/make_scenario.py)")
        runs = Path(out_dir).resolve() / "faults" / "runs"
        sim_env = {"sumo": sumo_versions(), "sim_code_sha256": code_sha256(SIM_CODE)}
        for loss in cfg.losses:
            fc = cfg.fault(loss)
            for pol in cfg.policies:
                # RunConfig fields of the run beyond scenario, policy, dynamics and seed
                settings = {"faults": fc.to_dict(), "fcd_period_s": 0.0, "sample_interval_s": 0.1}
                if cfg.end_s is not None:
                    settings["end_s"] = cfg.end_s
                if cfg.disturbance_start_s is not None:
                    settings["disturbance_start_s"] = cfg.disturbance_start_s
                # the DRL's run directory names its weights: another policy file runs anew
                tag = f"drl-{pol_sha[:10]}" if pol == "drl" else pol
                c = {"scenario": str(scen.resolve()), "scenario_sha256": dir_sha256(scen.parent),
                     "loss": loss, "policy": pol, "policy_arg": pol, "dynamics": cfg.dynamics,
                     "seed": cfg.sumo_seed, "run": settings, **sim_env}
                if pol == "drl":
                    c["policy_arg"] = str(Path(cfg.policy_file).resolve())
                    c["policy_identity"] = pol_sha
                # the directory is named by the hash of everything the run depends on
                c["run_dir"] = str(runs / f"{cfg.dynamics}_loss{round(loss * 100):02d}_{tag}_"
                                   f"{identity_key(c)}")
                items.append(("sumo", loss, pol, Task(SUMO_FN, c)))
    return items


def run(cfg: FaultsExperimentConfig, out_dir: Path | str, opts: ExecOptions,
        notes: list[str] | None = None) -> dict[str, Any]:
    import pandas as pd

    out_dir = Path(out_dir)
    fdir = out_dir / "faults"
    fdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items = make_tasks(cfg, out_dir)
    # analytic first (seconds), then the SUMO runs
    items.sort(key=lambda it: it[0] != "analytic")
    rep = run_tasks([t for *_, t in items], out_dir / "cache", opts)
    wall_tasks = time.perf_counter() - t0
    frames: dict[str, Any] = {}
    for half in ("analytic", "sumo"):
        rows = [{"loss": loss, "strategy": pol, **r}
                for (h, loss, pol, _), r in zip(items, rep.results, strict=True) if h == half]
        if rows:
            df = pd.DataFrame(rows)
            write_csv(df, fdir / f"{half}.csv")
            frames[half] = df
    fig = plot(frames, cfg, fdir / "faults.png")
    summary = {
        "experiment": "faults", "config": cfg, "notes": notes or [],
        "executor": {"workers": opts.n_workers(), "ray": opts.ray_address,
                     "tasks": len(items), "cached": rep.n_cached, "computed": rep.n_computed},
        "wall_s": {"tasks": wall_tasks, "total": time.perf_counter() - t0},
        "headline": headline(frames),
        "files": {"figure": str(fig), **{k: str(fdir / f"{k}.csv") for k in frames}},
        "environment": environment(),
    }
    write_json(fdir / "summary.json", summary)
    return summary


def headline(frames: dict[str, Any]) -> dict[str, float]:
    """Per strategy: metric at the largest loss vs loss 0 (% change; absolute for counts)."""
    out: dict[str, float] = {}
    for half, cols in (("analytic", ("capacity", "gh", "c_in_platoon")),
                       ("sumo", ("peak_ttci_mean", "peak_ttci_max"))):
        df = frames.get(half)
        if df is None:
            continue
        lo, hi = df["loss"].min(), df["loss"].max()
        for s in df["strategy"].unique():
            d = df[df["strategy"] == s]
            for col in cols:
                a = float(d[d["loss"] == lo][col].iloc[0])
                b = float(d[d["loss"] == hi][col].iloc[0])
                out[f"{half}.{s}.{col}.loss{lo:g}"] = a
                out[f"{half}.{s}.{col}.loss{hi:g}"] = b
                if a:
                    out[f"{half}.{s}.{col}.change_pct"] = (b - a) / abs(a) * 100.0
        if half == "sumo":
            for s in df["strategy"].unique():
                d = df[df["strategy"] == s]
                out[f"sumo.{s}.collisions.max"] = float(d["collisions"].max())
                if "flagged" in d:
                    out[f"sumo.{s}.flagged_runs"] = float(d["flagged"].sum())
    return out


PANELS = (
    ("analytic", "capacity", "lane capacity C [veh/h] (analytic)"),
    ("analytic", "gh", "stability discriminant G_h [-] (analytic)"),
    ("analytic", "c_in_platoon", "share of C vehicles in platoons [-] (analytic)"),
    ("sumo", "peak_ttci_mean", "peak average TTCI after disturbance [1/s] (SUMO)"),
    ("sumo", "peak_ttci_max", "peak maximum TTCI after disturbance [1/s] (SUMO)"),
    ("sumo", "collisions", "collisions / emergency brakings (SUMO)"),
    ("sumo", "recovery_s", "recovery time [s] (SUMO; no point = not recovered)"),
    ("sumo", "fault_fallback_vehicle_s", "time in a fault fallback pattern [veh-s] (SUMO)"),
)


def plot(frames: dict[str, Any], cfg: FaultsExperimentConfig, path: Path) -> Path:
    plt = pyplot()
    panels = [p for p in PANELS if p[0] in frames]
    ncol = 4 if len(panels) > 6 else 3
    nrow = max(1, -(-len(panels) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.5 * nrow), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (half, col, label) in zip(axes.flat, panels, strict=False):
        df = frames[half]
        for s in cfg.policies:
            d = df[df["strategy"] == s].sort_values("loss")
            x = d["loss"].to_numpy() * 100
            y = d[col].to_numpy(dtype=np.float64)
            ax.plot(x, y, STYLES[s], color=COLORS[s], marker="o", ms=4, label=LABELS[s])
            if col == "collisions":
                ax.plot(x, d["emergency_brakings"], ":", color=COLORS[s], marker="x", ms=4,
                        label=f"{LABELS[s]} emerg. brakings")
            elif f"{col}_sd" in d:
                sd = d[f"{col}_sd"].to_numpy() / np.sqrt(max(cfg.sequences, 1))
                ax.fill_between(x, d[col] - 2 * sd, d[col] + 2 * sd, color=COLORS[s], alpha=0.15)
        ax.set_xlim(-2.0, max(cfg.losses) * 100 + 2.0)  # same axis when points are missing
        ax.set_xlabel("V2V message loss rate [%]")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    kind = (f"bursty, mean burst {cfg.burst_length:g} intervals" if cfg.burst_length
            else "Bernoulli per link and interval")
    drl = (f"; DRL = {Path(cfg.policy_file).parent.name}/{Path(cfg.policy_file).name}"
           if "drl" in cfg.policies and cfg.policy_file else "")
    fig.suptitle(f"Platoon integrity under V2V loss ({kind}), P_CAV = P_CHV = {cfg.p_cav:g}, "
                 f"v_e = {cfg.v_e:g} m/s"
                 f"{drl}", fontsize=10)
    fig.tight_layout()
    return save_fig(fig, path)
