"""Sensitivity study (SPEC §6): G_h, capacity and reward against v_e and against l_max.

Every point uses the same random sequences (25 % of each type; common random numbers, so the
curves differ by the parameter, not by sampling noise).  One executor task per point.
Outputs in OUT/sensitivity/: points.csv, fig_sensitivity.png, summary.json.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core import MetricConfig, Penetration, RewardConfig, TopologyConfig, sample_types
from platoonctl.experiments import seams
from platoonctl.experiments.common import (
    COLORS,
    LABELS,
    STYLES,
    environment,
    file_sha256,
    find_policy,
    parse_floats,
    parse_list,
    pyplot,
    save_fig,
    topo_dict,
    write_csv,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, run_tasks
from platoonctl.experiments.generalization import evaluate_policies, resolve_policies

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
    v_ref: float = 20.0  # v_e of the l_max sweep [m/s]
    policies: tuple[str, ...] = ("drl", "ps2", "ps1", "oracle")
    policy_file: str | None = None

    def __post_init__(self) -> None:
        if self.sequences < 1 or self.n_veh < 2:
            raise ValueError(f"sequences/n: need >= 1 sequence of >= 2 vehicles, got "
                             f"{self.sequences} x {self.n_veh}")
        if not self.v_values and not self.l_values:
            raise ValueError("v_values/l_values: both empty")
        for v in (*self.v_values, self.v_ref):
            MetricConfig(v_ref=float(v))  # raises naming v_ref
        for v in self.l_values:
            TopologyConfig(l_max=v)


def run_point(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one (v_e, l_max) point -> mean and sd per policy and quantity."""
    rng = np.random.default_rng(cfg["seed"])
    types = sample_types(rng, cfg["sequences"], cfg["n_veh"], Penetration())
    topo = TopologyConfig(**cfg["topology"])
    res = evaluate_policies(
        types, cfg["policies"], topo, cfg["v_ref"], RewardConfig(), cfg.get("policy_file")
    )
    out: dict[str, Any] = {}
    for pol, d in res.items():
        for k, v in d.items():
            v = np.asarray(v, dtype=np.float64)
            out[f"{pol}.{k}.mean"] = float(np.nanmean(v))
            out[f"{pol}.{k}.sd"] = float(np.nanstd(v))
    return out


def make_tasks(cfg: SensitivityConfig) -> list[tuple[str, float, int | None, Task]]:
    base: dict[str, Any] = {
        "seed": cfg.seed, "sequences": cfg.sequences, "n_veh": cfg.n_veh,
        "policies": list(cfg.policies),
    }
    if "drl" in cfg.policies and cfg.policy_file:
        base["policy_file"] = cfg.policy_file
        base["policy_sha256"] = file_sha256(cfg.policy_file)
    out = []
    for v in cfg.v_values:
        c = dict(base, v_ref=float(v), topology=topo_dict(TopologyConfig()))
        out.append(("v_e", float(v), None, Task(TASK_FN, c)))
    for lm in cfg.l_values:
        c = dict(base, v_ref=cfg.v_ref, topology=topo_dict(TopologyConfig(l_max=lm)))
        out.append(("l_max", cfg.v_ref, lm, Task(TASK_FN, c)))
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
                ax.set_xlabel(f"maximum platoon size l_max [veh] (v_e = {cfg.v_ref} m/s)")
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
    roots = seams._ve_for_ps2_gh(types, PAPER_PS2_GH, TopologyConfig())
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
    pfile = find_policy(args.policy)
    kept, notes = resolve_policies(pols, str(pfile) if pfile else None)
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
        v_ref=args.v_ref, policies=kept, policy_file=str(pfile) if "drl" in kept else None,
    )
    return cfg, notes
