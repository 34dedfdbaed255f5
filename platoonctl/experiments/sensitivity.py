"""Sensitivity study (SPEC §6): G_h, capacity and reward against v_e and against l_max.

Every point uses the same random sequences (25 % of each type; common random numbers, so the
curves differ by the parameter, not by sampling noise).  One executor task per point.
Outputs in OUT/sensitivity/: points.csv, fig_sensitivity.png, summary.json.

Also the pure reference-speed study (formerly ``platoonctl.sensitivity``, used by
``tools/ve_study.py``): how much any policy can gain over PS2 depends strongly on the v_e at
which G_h and capacity are evaluated, and the paper does not state v_e.  ``ve_point`` /
``ve_sweep`` evaluate PS1, PS2, the oracle and further policies on the same sequences for a
grid of v_e; ``find_ve_for_ps2_gh`` finds the v_e at which PS2's mean G_h equals a target
(the paper's -2.15 at 25 % of each type); ``max_gh_gain`` is the exact best G_h change under a
capacity-loss limit.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core import MetricConfig, Penetration, RewardConfig, TopologyConfig, sample_types
from platoonctl.core.analytic_metrics import reward_terms, sequence_metrics
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.topology import Scheme, build_topology
from platoonctl.experiments import stats
from platoonctl.experiments.common import (
    ANALYTIC_CODE,
    COLORS,
    LABELS,
    STYLES,
    code_sha256,
    drl_policy,
    environment,
    model_dynamics,
    model_identity,
    model_profile,
    parse_floats,
    parse_list,
    pyplot,
    save_fig,
    topo_dict,
    write_csv,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, run_tasks
from platoonctl.experiments.generalization import evaluate_policies
from platoonctl.policy.identity import policy_identity

TASK_FN = "platoonctl.experiments.sensitivity:run_point"
PAPER_PS2_GH = -2.15  # the paper's PS2 G_h at 25 % of each type (SPEC §7)
QUANTITIES = (
    ("gh", "G_h [-]"),
    ("capacity", "lane capacity C [veh/h]"),
    ("reward", "reward r vs PS2 [%]"),
)


@dataclass(frozen=True)
class SensitivityConfig:
    v_values: tuple[float, ...] = (15, 16, 17, 18, 19, 19.5, 20, 20.5, 21, 21.5, 22, 23, 24, 25)
    l_values: tuple[int | None, ...] = (2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 40, None)
    sequences: int = 50
    n_veh: int = 1000
    seed: int = 0
    v_e: float = V_E_DEFAULT_MS  # v_e of the l_max sweep [m/s]
    policies: tuple[str, ...] = ("drl", "ps2", "ps1", "oracle")
    policy_file: str | None = None
    model: str = "paper"  # traffic model of capacity and G_h (--model)

    def __post_init__(self) -> None:
        if self.sequences < 1 or self.n_veh < 2:
            raise ValueError(f"sequences/n: need >= 1 sequence of >= 2 vehicles, got "
                             f"{self.sequences} x {self.n_veh}")
        if not self.v_values and not self.l_values:
            raise ValueError("v_values/l_values: both empty")
        for v in (*self.v_values, self.v_e):
            MetricConfig(v_e=float(v), profile=model_profile(self.model))  # names v_e
        for v in self.l_values:
            TopologyConfig(l_max=v)


def run_point(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one (v_e, l_max) point -> mean, sd and the 95 % t CI half-width of the
    mean (over the sequences) per policy and quantity."""
    rng = np.random.default_rng(cfg["seed"])
    types = sample_types(rng, cfg["sequences"], cfg["n_veh"], Penetration())
    topo = TopologyConfig(**cfg["topology"])
    res = evaluate_policies(
        types, cfg["policies"], topo, cfg["v_e"], RewardConfig(), cfg.get("policy_file"),
        cfg.get("model", "paper"))
    out: dict[str, Any] = {}
    for pol, d in res.items():
        for k, v in d.items():
            v = np.asarray(v, dtype=np.float64)
            out[f"{pol}.{k}.mean"] = float(np.nanmean(v))
            out[f"{pol}.{k}.sd"] = float(np.nanstd(v))
            out[f"{pol}.{k}.ci"] = stats.mean_ci(v).half
    return out


def make_tasks(cfg: SensitivityConfig) -> list[tuple[str, float, int | None, Task]]:
    base: dict[str, Any] = {
        "seed": cfg.seed, "sequences": cfg.sequences, "n_veh": cfg.n_veh,
        "policies": list(cfg.policies),
        "code_sha256": code_sha256(ANALYTIC_CODE + ("experiments/sensitivity.py",)),
        **model_identity(cfg.model),
    }
    if "drl" in cfg.policies and cfg.policy_file:
        base["policy_file"] = cfg.policy_file
        base["policy_identity"] = policy_identity(cfg.policy_file)
    out = []
    for v in cfg.v_values:
        c = dict(base, v_e=float(v), topology=topo_dict(TopologyConfig()))
        out.append(("v_e", float(v), None, Task(TASK_FN, c)))
    for lm in cfg.l_values:
        c = dict(base, v_e=cfg.v_e, topology=topo_dict(TopologyConfig(l_max=lm)))
        out.append(("l_max", cfg.v_e, lm, Task(TASK_FN, c)))
    return out


def plot(df: Any, policies: tuple[str, ...], path: Path, cfg: SensitivityConfig) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    dv = df[df["axis"] == "v_e"].sort_values("v_e")
    dl = df[df["axis"] == "l_max"].reset_index(drop=True)
    lx = np.arange(len(dl))
    l_labels = ["∞" if pd_isnull(v) else str(int(v)) for v in dl["l_max"]]
    for j, (q, label) in enumerate(QUANTITIES):
        for row, (d, x) in enumerate(((dv, dv["v_e"].to_numpy()), (dl, lx))):
            ax = axes[row, j]
            if len(d) == 0:
                ax.set_visible(False)
                continue
            for pol in policies:
                mu = d[f"{pol}.{q}.mean"].to_numpy()
                sd = d[f"{pol}.{q}.sd"].to_numpy()
                ax.plot(x, mu, STYLES[pol], marker="o", ms=3, color=COLORS[pol],
                        label=LABELS[pol])
                ax.fill_between(x, mu - sd, mu + sd, color=COLORS[pol], alpha=0.12, lw=0)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_xlabel("reference speed v_e [m/s]")
            else:
                ax.set_xlabel(f"maximum platoon size l_max [veh] (v_e = {cfg.v_e} m/s)")
                ax.set_xticks(lx, l_labels)
    for ax in axes.ravel():
        if ax.get_visible():
            ax.legend(fontsize=8, title="strategy (mean ± sd)", title_fontsize=8)
            break
    fig.suptitle(
        f"Sensitivity at 25 % of each type: {cfg.sequences} sequences of N = {cfg.n_veh} "
        "(same sequences at every point)"
    )
    fig.tight_layout()
    return save_fig(fig, path)


def pd_isnull(v: Any) -> bool:
    return v is None or (isinstance(v, float) and np.isnan(v))


def headline(df: Any, policies: tuple[str, ...]) -> dict[str, Any]:
    """Where the best reward over PS2 (the oracle) is largest, and its value at v_e = 20."""
    out: dict[str, Any] = {}
    dv = df[df["axis"] == "v_e"]
    for pol in policies:
        if pol == "ps2" or f"{pol}.reward.mean" not in dv:
            continue
        if len(dv):
            i = int(dv[f"{pol}.reward.mean"].to_numpy().argmax())
            out[f"{pol}_best_reward_pct"] = float(dv[f"{pol}.reward.mean"].iloc[i])
            out[f"{pol}_best_reward_at_v_e"] = float(dv["v_e"].iloc[i])
            at20 = dv[np.isclose(dv["v_e"], 20.0)]
            if len(at20):
                out[f"{pol}_reward_at_v_e_20_pct"] = float(at20[f"{pol}.reward.mean"].iloc[0])
    return out


def run(
    cfg: SensitivityConfig, out_dir: Path, opts: ExecOptions, notes: list[str] | None = None
) -> dict[str, Any]:
    import pandas as pd

    out_dir = Path(out_dir)
    sdir = out_dir / "sensitivity"
    sdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items = make_tasks(cfg)
    rep = run_tasks([t for *_, t in items], out_dir / "cache", opts)
    rows = []
    for (axis, v, lm, _), r in zip(items, rep.results, strict=True):
        rows.append({"axis": axis, "v_e": v, "l_max": np.nan if lm is None else lm, **r})
    df = pd.DataFrame(rows)
    write_csv(df, sdir / "points.csv")
    head = headline(df, cfg.policies)
    # where does PS2's G_h equal the paper's -2.15?  (the paper does not state v_e)
    types = sample_types(np.random.default_rng(cfg.seed), cfg.sequences, cfg.n_veh, Penetration())
    roots = [float(v) for v in find_ve_for_ps2_gh(types, PAPER_PS2_GH, 15.0, 25.0,
                                                  TopologyConfig())]
    if roots is not None:
        head["v_e_where_ps2_gh_equals_paper"] = roots
    plot(df, cfg.policies, sdir / "fig_sensitivity.png", cfg)
    summary = {
        "experiment": "sensitivity", "config": cfg, "notes": notes or [],
        "executor": {"workers": opts.n_workers(), "ray": opts.ray_address, "tasks": len(items),
                     "cached": rep.n_cached, "computed": rep.n_computed},
        "wall_s": {"total": time.perf_counter() - t0},
        "headline": head,
        "environment": environment(),
        "files": {"points": "points.csv", "figure": "fig_sensitivity.png"},
    }
    write_json(sdir / "summary.json", summary)
    return summary


def config_from_args(args: argparse.Namespace) -> tuple[SensitivityConfig, list[str]]:
    pols = tuple(parse_list(args.policies, ("drl", "ps2", "ps1", "oracle"), "policies"))
    kept, notes, pfile = drl_policy(pols, args.policy,
                                    model_dynamics(getattr(args, "model", "paper")))
    if not kept:
        raise ValueError("policies: none of the requested strategies is available")
    lv: list[int | None] = []
    for s in parse_list(args.l_values, None, "l-values") if args.l_values else []:
        if s in ("none", "inf", "unbounded"):
            lv.append(None)
        else:
            try:
                lv.append(int(s))
            except ValueError:
                raise ValueError(f"l-values: expected integers or 'none', got {s!r}") from None
    cfg = SensitivityConfig(
        v_values=tuple(parse_floats(args.v_values, "v-values")) if args.v_values else (),
        l_values=tuple(lv), sequences=args.sequences, n_veh=args.n_veh, seed=args.seed,
        v_e=args.v_e, policies=kept, policy_file=pfile,
        model=getattr(args, "model", "paper"),
    )
    return cfg, notes


# --------------------------------------------------------------------------- v_e study (pure)


#: a policy for the study: (types (E, N), metric config) -> actions (E, N)
PolicyFn = Callable[[NDArray[np.int8], MetricConfig], NDArray]



def _scheme_metrics(types, topo_cfg: TopologyConfig, scheme: Scheme, mc: MetricConfig):
    topo = build_topology(types, None, replace(topo_cfg, scheme=scheme), v_e=mc.v_e,
                          spacing_m=mc.loose_spacing(types))
    return sequence_metrics(topo, mc)


def ps2_gh(types: NDArray, v_e: float, topo_cfg: TopologyConfig | None = None) -> float:
    """Mean over the sequences of PS2's G_h at reference speed v_e [m/s]."""
    mc = MetricConfig(v_e=float(v_e))
    return float(_scheme_metrics(types, topo_cfg or TopologyConfig(), Scheme.PS2, mc).gh.mean())


def find_ve_for_ps2_gh(
    types: NDArray,
    target: float = PAPER_PS2_GH,
    lo: float = 15.0,
    hi: float = 25.0,
    topo_cfg: TopologyConfig | None = None,
    tol: float = 1e-6,
) -> list[float]:
    """Every v_e in [lo, hi] at which PS2's mean G_h equals ``target`` (grid scan + bisection)."""
    grid = np.linspace(lo, hi, 101)
    f = np.array([ps2_gh(types, v, topo_cfg) - target for v in grid])
    roots: list[float] = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], f[:-1], f[1:], strict=True):
        if fa == 0:
            roots.append(float(a))
        if fa * fb >= 0:
            continue
        while b - a > tol:
            m = 0.5 * (a + b)
            fm = ps2_gh(types, m, topo_cfg) - target
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b = m
        roots.append(0.5 * (a + b))
    if f[-1] == 0:
        roots.append(float(grid[-1]))
    return roots


def ve_point(
    types: NDArray,
    v_e: float,
    topo_cfg: TopologyConfig | None = None,
    reward_cfg: RewardConfig | None = None,
    policies: Mapping[str, PolicyFn] | None = None,
) -> dict[str, float]:
    """Means over the sequences at one v_e: capacity, G_h and platoon statistics of PS1, PS2,
    the oracle (and ``policies``), with each policy's reward and terms against PS2."""
    tc = topo_cfg or TopologyConfig()
    rc = reward_cfg or RewardConfig()
    mc = MetricConfig(v_e=float(v_e))
    out: dict[str, float] = {"v_e": float(v_e)}
    base = _scheme_metrics(types, tc, Scheme.PS2, mc)
    runs: dict[str, object] = {"ps2": base, "ps1": _scheme_metrics(types, tc, Scheme.PS1, mc)}
    from platoonctl.core.oracle import solve_oracle

    orc = solve_oracle(types, tc, mc, rc)
    road = mc.loose_spacing(types)
    topo = build_topology(types, orc.actions, tc, v_e=mc.v_e, spacing_m=road)
    runs["oracle"] = sequence_metrics(topo, mc)
    for name, fn in (policies or {}).items():
        acts = np.asarray(fn(types, mc))
        runs[name] = sequence_metrics(build_topology(types, acts, tc, v_e=mc.v_e,
                                                     spacing_m=road), mc)
    for name, m in runs.items():
        for k in ("capacity", "gh", "mean_size", "max_size", "n_platoons"):
            out[f"{name}_{k}"] = float(np.mean(getattr(m, k)))
        rt = reward_terms(m.capacity, m.gh, base.capacity, base.gh, rc,
                          scale=mc.stability_scale(base.gh))
        out[f"{name}_reward"] = float(rt.reward.mean())
        out[f"{name}_reward_median"] = float(np.median(rt.reward))
        out[f"{name}_r_capacity"] = float(rt.r_capacity.mean())
        out[f"{name}_r_stability"] = float(rt.r_stability.mean())
        out[f"{name}_penalized_share"] = float((rt.r_penalty < 0).mean())
    return out


def ve_sweep(
    types: NDArray,
    v_grid: Sequence[float],
    topo_cfg: TopologyConfig | None = None,
    reward_cfg: RewardConfig | None = None,
    policies: Mapping[str, PolicyFn] | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """``ve_point`` for every v_e of the grid (one row each)."""
    it: Sequence[float] = v_grid
    if progress:
        from tqdm import tqdm

        it = tqdm(v_grid, desc="v_e sweep", unit="v_e")
    return [ve_point(types, v, topo_cfg, reward_cfg, policies) for v in it]


def max_gh_gain(
    types: NDArray,
    v_e: float,
    capacity_loss: float,
    topo_cfg: TopologyConfig | None = None,
) -> dict[str, float]:
    """The exact largest mean G_h change [% of |PS2 G_h|] any join policy can reach while losing
    at most ``capacity_loss`` (fraction) of PS2's capacity on every sequence.

    It is the oracle of the objective r_stab subject to r_cap >= -100 capacity_loss (a penalty
    large enough to be a hard constraint)."""
    rc = RewardConfig(
        w_capacity=0.0, w_stability=1.0, w_penalty=1e9, penalty_threshold=float(capacity_loss)
    )
    from platoonctl.core.oracle import solve_oracle

    res = solve_oracle(types, topo_cfg or TopologyConfig(), MetricConfig(v_e=float(v_e)), rc)
    return {
        "v_e": float(v_e),
        "capacity_loss_limit_pct": 100.0 * float(capacity_loss),
        "r_stability": float(res.r_stability.mean()),
        "r_capacity": float(res.r_capacity.mean()),
        "gh": float(res.gh.mean()),
    }
