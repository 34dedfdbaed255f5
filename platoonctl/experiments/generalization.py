"""Generalization sweep (SPEC §8.1, the paper's Fig. 6): random trials with P_CAV = P_CHV ~ U[0, p_max].

Each trial t draws its own generator ``default_rng([seed, t])``, so a trial's sequence and
numbers do not depend on how trials are chunked or scheduled.  Trials are batched into chunks
(one executor task each) because the core is vectorised over sequences.

Outputs in OUT/generalization/: trials.csv (one row per trial), binned.csv (binned mean and sd
against P_CAV), fig6_generalization.png, summary.json (config, timings, headline numbers).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core import (
    RewardConfig,
    TopologyConfig,
    build_topology,
    reward_terms,
    sequence_metrics,
)
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.types import N_TYPES
from platoonctl.experiments import bridge, stats
from platoonctl.experiments.common import (
    ANALYTIC_CODE,
    COLORS,
    LABELS,
    STYLES,
    code_sha256,
    environment,
    metric_from,
    model_identity,
    pyplot,
    save_fig,
    topo_dict,
    topo_from,
    write_csv,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, run_tasks
from platoonctl.policy.identity import policy_identity

#: per-policy columns of the trial table
METRICS = ("reward", "r_capacity", "r_stability", "capacity", "gh", "mean_size", "max_size",
           "n_platoons")
#: the six panels of Fig. 6: (column, axis label)
PANELS = (
    ("reward", "reward r [%]"),
    ("capacity", "lane capacity C [veh/h]"),
    ("gh", "stability discriminant G_h [-]"),
    ("mean_size", "mean platoon size [veh]"),
    ("max_size", "max platoon size [veh]"),
    ("n_platoons", "number of platoons [-]"),
)
LOG_PANELS = ("mean_size", "max_size")
TASK_FN = "platoonctl.experiments.generalization:run_chunk"
POLICY_ORDER = ("drl", "ps2", "ps1", "oracle")


@dataclass(frozen=True)
class GeneralizationConfig:
    trials: int = 10_000
    n_veh: int = 1000
    seed: int = 0
    p_max: float = 0.5  # P_CAV = P_CHV ~ U[0, p_max]; P_AV = P_HV = 0.5 - P_CAV
    v_e: float = V_E_DEFAULT_MS  # [m/s]
    policies: tuple[str, ...] = ("drl", "ps2", "ps1", "oracle")
    policy_file: str | None = None
    topology: TopologyConfig = field(default_factory=TopologyConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    chunk: int = 250  # trials per task
    bins: int = 20
    model: str = "paper"  # traffic model of capacity and G_h (--model)
    #: fixed CAV/CHV/AV/HV shares of every trial (--mix-from SCENARIO) instead of the paper's
    #: P_CAV = P_CHV ~ U[0, p_max]
    mix: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.mix is not None and not (len(self.mix) == 4 and min(self.mix) >= 0
                                         and abs(sum(self.mix) - 1.0) < 1e-6):
            raise ValueError(f"mix: four shares summing to 1, got {self.mix!r}")
        if self.trials < 1:
            raise ValueError(f"trials: need at least 1, got {self.trials}")
        if self.n_veh < 2:
            raise ValueError(f"n_veh: need at least 2 vehicles, got {self.n_veh}")
        if not (0 < self.p_max <= 0.5):
            raise ValueError(f"p_max: must be in (0, 0.5], got {self.p_max}")
        if self.chunk < 1:
            raise ValueError(f"chunk: need at least 1, got {self.chunk}")
        if self.bins < 1:
            raise ValueError(f"bins: need at least 1, got {self.bins}")
        metric_from(self.v_e, self.model)  # validates v_e and the model
        for p in self.policies:
            if p not in ("drl", "ps2", "ps1", "oracle"):
                raise ValueError(f"policies: unknown {p!r}")
        if "drl" in self.policies and self.policy_file is None:
            raise ValueError("policy_file: needed for the drl policy")


# --------------------------------------------------------------------------- task (pure)


def sample_trials(seed: int, start: int, count: int, n_veh: int, p_max: float,
                  mix: tuple[float, ...] | None = None) -> tuple[
    NDArray[np.float64], NDArray[np.int8]
]:
    """Trials start..start+count-1 -> (P_CAV (count,), types (count, n_veh)); ``mix``: every
    trial's types i.i.d. with these CAV/CHV/AV/HV shares."""
    p = np.empty(count)
    types = np.empty((count, n_veh), dtype=np.int8)
    for j in range(count):
        rng = np.random.default_rng([seed, start + j])
        if mix is not None:
            pc = float(mix[0])
            cdf = np.cumsum(mix)[:-1]
            types[j] = np.searchsorted(cdf, rng.random(n_veh), side="right")
            p[j] = pc
            continue
        pc = rng.uniform(0.0, p_max)
        cdf = np.cumsum([pc, pc, 0.5 - pc, 0.5 - pc])[:-1]
        types[j] = np.searchsorted(cdf, rng.random(n_veh), side="right")
        p[j] = pc
    assert types.max(initial=0) < N_TYPES
    return p, types


def evaluate_policies(
    types: NDArray[np.int8],
    policies: tuple[str, ...] | list[str],
    topo: TopologyConfig,
    v_e: float,
    reward: RewardConfig,
    policy_file: str | None = None,
    model: str = "paper",
) -> dict[str, dict[str, NDArray]]:
    """Metrics of each policy on a batch of sequences; the reward's baseline is PS2."""
    mcfg = metric_from(v_e, model)
    ps2_cfg = topo_from(topo_dict(topo), "ps2")
    # a calibrated profile: one-shot topologies are range-checked on the road before any
    # platoon forms, as SUMO measures it (core.equilibrium); the paper's: its analytic spacings
    prof = mcfg.calibrated
    sp = mcfg.loose_spacing(types)
    base = sequence_metrics(build_topology(types, config=ps2_cfg, v_e=v_e, spacing_m=sp), mcfg)
    out: dict[str, dict[str, NDArray]] = {}
    for pol in policies:
        if pol == "ps2":
            m = base
        elif pol == "ps1":
            cfg = topo_from(topo_dict(topo), "ps1")
            m = sequence_metrics(build_topology(types, config=cfg, v_e=v_e, spacing_m=sp), mcfg)
        elif pol == "drl":
            assert policy_file is not None
            m = sequence_metrics(bridge._drl_rollout(types, policy_file, ps2_cfg, v_e, prof)[0],
                                 mcfg)
        elif pol == "oracle":
            act = np.stack([bridge._oracle(t, ps2_cfg, mcfg, reward) for t in types])
            m = sequence_metrics(build_topology(types, act, ps2_cfg, v_e=v_e, spacing_m=sp),
                                 mcfg)
        else:
            raise ValueError(f"policies: unknown {pol!r}")
        rt = reward_terms(m.capacity, m.gh, base.capacity, base.gh, reward,
                          scale=mcfg.stability_scale(base.gh))
        out[pol] = {
            "reward": rt.reward, "r_capacity": rt.r_capacity, "r_stability": rt.r_stability,
            "capacity": m.capacity, "gh": m.gh, "mean_size": m.mean_size,
            "max_size": m.max_size, "n_platoons": m.n_platoons,
        }
    return out


def run_chunk(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: trials [start, start+count) -> columns of the trial table (lists)."""
    t0, c0 = time.perf_counter(), time.process_time()
    p, types = sample_trials(cfg["seed"], cfg["start"], cfg["count"], cfg["n_veh"], cfg["p_max"],
                             cfg.get("mix"))
    t_sample, c_sample = time.perf_counter() - t0, time.process_time() - c0
    topo = TopologyConfig(**cfg["topology"])
    rew = RewardConfig(**cfg["reward"])
    cols: dict[str, Any] = {
        "trial": list(range(cfg["start"], cfg["start"] + cfg["count"])), "p_cav": p.tolist(),
    }
    timing = {"sample": t_sample}
    cpu = {"sample": c_sample}
    for pol in cfg["policies"]:
        t1, c1 = time.perf_counter(), time.process_time()
        res = evaluate_policies(types, [pol], topo, cfg["v_e"], rew, cfg.get("policy_file"),
                                cfg.get("model", "paper"))
        for k, v in res[pol].items():
            cols[f"{pol}.{k}"] = np.asarray(v, dtype=np.float64).tolist()
        timing[pol] = time.perf_counter() - t1
        cpu[pol] = time.process_time() - c1
    # wall and CPU seconds of the task's parts (CPU: what an unloaded core would need)
    return {"columns": cols, "timing_s": timing, "cpu_s": cpu}


# --------------------------------------------------------------------------- shell


def make_tasks(cfg: GeneralizationConfig) -> list[Task]:
    base = {
        "seed": cfg.seed, "n_veh": cfg.n_veh, "p_max": cfg.p_max, "v_e": cfg.v_e,
        "topology": topo_dict(cfg.topology), "reward": {
            "w_capacity": cfg.reward.w_capacity, "w_stability": cfg.reward.w_stability,
            "w_penalty": cfg.reward.w_penalty, "penalty_threshold": cfg.reward.penalty_threshold,
        },
    }
    if cfg.mix is not None:  # only then: the paper sweep's task keys stay as they were
        base["mix"] = [float(x) for x in cfg.mix]
    base["code_sha256"] = code_sha256(ANALYTIC_CODE)  # a code change is a new result
    base |= model_identity(cfg.model)
    if "drl" in cfg.policies and cfg.policy_file:
        base["policy_file"] = cfg.policy_file
        # the policy's whole content (weights + sidecar), not its name, identifies it
        base["policy_identity"] = policy_identity(cfg.policy_file)
    tasks = []
    for start in range(0, cfg.trials, cfg.chunk):
        count = min(cfg.chunk, cfg.trials - start)
        # one task per (chunk, policy): a policy added later reuses the cached others
        for pol in cfg.policies:
            c = dict(base, start=start, count=count, policies=[pol])
            if pol != "drl":
                c.pop("policy_file", None)
                c.pop("policy_identity", None)
            tasks.append(Task(TASK_FN, c))
    return tasks


def collect(results: list[dict[str, Any]]) -> Any:
    """Task results -> one trial table (pandas DataFrame), one row per trial."""
    import pandas as pd

    frames: dict[int, dict[str, Any]] = {}
    for r in results:
        cols = r["columns"]
        start = cols["trial"][0]
        frames.setdefault(start, {}).update(cols)
    df = pd.concat([pd.DataFrame(frames[s]) for s in sorted(frames)], ignore_index=True)
    pols = [c.split(".")[0] for c in df.columns if "." in c]
    order = ["trial", "p_cav"] + [
        f"{p}.{m}" for p in dict.fromkeys(q for q in POLICY_ORDER if q in pols) for m in METRICS
    ]
    return df[order]


def binned(df: Any, policies: tuple[str, ...], bins: int, p_max: float) -> Any:
    """Binned mean and sd of every policy metric against P_CAV."""
    import pandas as pd

    edges = np.linspace(0.0, p_max, bins + 1)
    idx = np.clip(np.searchsorted(edges, df["p_cav"].to_numpy(), side="right") - 1, 0, bins - 1)
    g = df.assign(bin=idx).groupby("bin")
    rows = []
    for b, part in g:
        row: dict[str, Any] = {
            "p_cav_lo": edges[b], "p_cav_hi": edges[b + 1],
            "p_cav_mid": 0.5 * (edges[b] + edges[b + 1]), "n": len(part),
        }
        for pol in policies:
            for m in METRICS:
                v = part[f"{pol}.{m}"]
                row[f"{pol}.{m}.mean"] = v.mean()
                row[f"{pol}.{m}.sd"] = v.std(ddof=0)
                row[f"{pol}.{m}.ci"] = stats.mean_ci(v.to_numpy()).half  # 95 % t, of the mean
        rows.append(row)
    return pd.DataFrame(rows)


def headline(df: Any, policies: tuple[str, ...], threshold_pct: float = 5.0) -> dict[str, Any]:
    """Paper's headline: G_h gain of DRL over PS2 and PS1 for P_CAV > 0.1 (mean of per-trial %)."""
    out: dict[str, Any] = {"n_trials": len(df)}
    sel = df[df["p_cav"] > 0.1]
    out["n_trials_pcav_gt_0.1"] = len(sel)
    for pol in policies:
        for ref in ("ps2", "ps1"):
            if pol == ref or ref not in policies:
                continue
            g, gb = sel[f"{pol}.gh"], sel[f"{ref}.gh"]
            out[f"gh_gain_{pol}_vs_{ref}_pct"] = float(((g - gb) / gb.abs() * 100).mean())
            out[f"gh_gain_of_means_{pol}_vs_{ref}_pct"] = float(
                (g.mean() - gb.mean()) / abs(gb.mean()) * 100
            )
        for m in ("reward", "capacity", "gh", "mean_size", "max_size", "n_platoons"):
            out[f"{pol}.{m}.mean_all"] = float(df[f"{pol}.{m}"].mean())
    if "drl" in policies and "ps2" in policies:
        g, gb = sel["drl.gh"], sel["ps2.gh"]
        out["gh_gain_drl_vs_ps2_pct_ci"] = stats.mean_ci((g - gb) / gb.abs() * 100).to_dict()
        out["drl_penalty"] = penalty_by_band(df, threshold_pct)
    if "drl" in policies and "oracle" in policies:
        beyond = df["drl.gh"] > df["oracle.gh"] + 1e-9
        viol = beyond & (df["drl.r_capacity"] < -threshold_pct)
        out["drl_gh_beyond_oracle"] = {
            "trials": int(beyond.sum()), "of_which_capacity_loss_beyond_limit": int(viol.sum()),
            "share_violating": float(viol.sum() / beyond.sum()) if beyond.any() else None,
            "threshold_pct": threshold_pct,
        }
    return out


def penalty_by_band(df: Any, threshold_pct: float, width: float = 0.1) -> dict[str, Any]:
    """Per P_CAV band: share of trials where DRL loses more than the capacity limit (the
    reward's penalty fires), DRL's mean reward (t CI) and G_h gain vs PS2 (t CI), and the
    lowest P_CAV from which on DRL is penalised in more than half of the trials."""
    bands = []
    edges = np.arange(0.0, df["p_cav"].max() + width, width)
    for lo in edges[:-1] if edges.size > 1 else edges:
        part = df[(df["p_cav"] >= lo) & (df["p_cav"] < lo + width)]
        if part.empty:
            continue
        pen = part["drl.r_capacity"] < -threshold_pct
        gain = (part["drl.gh"] - part["ps2.gh"]) / part["ps2.gh"].abs() * 100
        bands.append({
            "p_cav_lo": float(lo), "p_cav_hi": float(lo + width), "trials": len(part),
            "share_penalised": float(pen.mean()),
            "reward": stats.mean_ci(part["drl.reward"]).to_dict(),
            "gh_gain_vs_ps2_pct": stats.mean_ci(gain).to_dict(),
            "reward_vs_ps2": stats.verdict(stats.paired_p(part["drl.reward"].to_numpy()),
                                           part["drl.reward"].to_numpy()),
        })
    start = None
    for b in reversed(bands):  # the band from which on every band is mostly penalised
        if b["share_penalised"] > 0.5:
            start = b["p_cav_lo"]
        else:
            break
    return {"threshold_pct": threshold_pct, "bands": bands, "mostly_penalised_from": start}


def plot(bdf: Any, policies: tuple[str, ...], path: Path, title: str) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    x = bdf["p_cav_mid"].to_numpy()
    for ax, (m, label) in zip(axes.ravel(), PANELS, strict=True):
        for pol in policies:
            mu = bdf[f"{pol}.{m}.mean"].to_numpy()
            sd = bdf[f"{pol}.{m}.sd"].to_numpy()
            ax.plot(x, mu, STYLES[pol], color=COLORS[pol], label=LABELS[pol], lw=1.8)
            ax.fill_between(x, mu - sd, mu + sd, color=COLORS[pol], alpha=0.15, lw=0)
        ax.set_xlabel("P_CAV = P_CHV [-]")
        ax.set_ylabel(label + (" (log)" if m in LOG_PANELS else ""))
        if m in LOG_PANELS:  # unbounded PS2 platoons grow to hundreds near P_CAV = 0.5
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(title="strategy (mean ± sd)", fontsize=9)
    fig.suptitle(title)
    fig.tight_layout()
    return save_fig(fig, path)


def _loadavg() -> float | None:
    try:
        import os

        return os.getloadavg()[0]
    except OSError:
        return None


def run(
    cfg: GeneralizationConfig, out_dir: Path, opts: ExecOptions, notes: list[str] | None = None
) -> dict[str, Any]:
    """Run (or resume) the sweep, write tables, figure and summary -> the summary dict."""
    out_dir = Path(out_dir)
    gdir = out_dir / "generalization"
    gdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tasks = make_tasks(cfg)
    rep = run_tasks(tasks, out_dir / "cache", opts)
    df = collect(rep.results)
    wall_tasks = time.perf_counter() - t0
    bdf = binned(df, cfg.policies, cfg.bins, cfg.p_max)
    write_csv(df, gdir / "trials.csv")
    write_csv(bdf, gdir / "binned.csv")
    plot(
        bdf, cfg.policies, gdir / "fig6_generalization.png",
        f"Generalization: {cfg.trials} trials, N = {cfg.n_veh}, v_e = {cfg.v_e} m/s, "
        f"P_AV = P_HV = 0.5 - P_CAV",
    )
    # compute seconds per policy, summed over tasks (from each task's own timer)
    per_policy: dict[str, float] = {}
    cpu_policy: dict[str, float] = {}
    for t, r in zip(tasks, rep.results, strict=True):
        pol = t.config["policies"][0]
        for acc, key in ((per_policy, "timing_s"), (cpu_policy, "cpu_s")):
            d = r.get(key, {})
            acc[pol] = acc.get(pol, 0.0) + float(d.get(pol, 0.0))
            acc["sample"] = acc.get("sample", 0.0) + float(d.get("sample", 0.0))
    summary = {
        "experiment": "generalization",
        "config": cfg,
        "notes": notes or [],
        "executor": {
            "workers": opts.n_workers(), "ray": opts.ray_address, "tasks": len(tasks),
            "cached": rep.n_cached, "computed": rep.n_computed,
        },
        "wall_s": {"tasks": wall_tasks, "total": time.perf_counter() - t0},
        "compute_s_by_policy": per_policy,
        "cpu_s_by_policy": cpu_policy,
        "load_avg_1min": _loadavg(),
        "headline": headline(df, cfg.policies, cfg.reward.penalty_threshold * 100),
        "environment": environment(),
        "files": {
            "trials": "trials.csv", "binned": "binned.csv", "figure": "fig6_generalization.png",
        },
    }
    write_json(gdir / "summary.json", summary)
    return summary
