"""(d) of ``experiment validate``: does the profile order the strategies as SUMO does?

Per dynamics x penetration x drivers, the replicated disturbance grid (``experiments/
disturbance``: R replications, each a new type order and SUMO seed, all strategies paired on
it; runs are cached by their full identity) gives each strategy's measured leader-excluded
integrated speed SD and string amplification.  Beside them, the profile's prediction for the
same replication: the strategy's analytic topology on the replication's type order (PS1, PS2,
none = PS2 rules with nobody joining, DRL = the policy's own decision rounds at v_e, oracle = the
exact optimum of the profile's objective at v_e), scored
with the profile of that dynamics (paper -> ``paper``, sumo -> ``--model``): G_h and capacity.

Kendall tau over the strategies between the mean predicted G_h and the mean measured speed
SD (sign flipped: a higher G_h should mean a smaller SD), so +1 = the profile orders the
strategies exactly as SUMO measured.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.profile import ModelProfile
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.experiments.dist_predict import predicted
from platoonctl.experiments.dist_reward import add_measured, predicted_terms

STRATEGIES = ("drl", "ps2", "ps1", "none", "oracle")
#: the cell of the measured reward: one per drivers x dynamics x penetration
REWARD_CELL = ("drivers", "dynamics", "p_cav")
#: (c): a strategy whose settled SUMO flow misses the profile's capacity of the topology it
#: forms by more than this (relative, mean over the replications) is flagged: the analytic
#: model the policy was trained on does not describe the road it builds in SUMO
CAPACITY_TOL = 0.01


@dataclass(frozen=True)
class OrdersConfig:
    dynamics: tuple[str, ...] = ("paper", "sumo")
    penetrations: tuple[float, ...] = (0.3, 0.4)
    strategies: tuple[str, ...] = STRATEGIES
    policy_file: str | None = None
    policy_by_dynamics: tuple[tuple[str, str], ...] = ()  # as in DisturbanceConfig
    #: the profile of the sumo dynamics (validate's --model): the oracle's runs optimise it
    model: str = "sumo"
    replications: int = 10
    drivers: tuple[str, ...] = ("paper", "human")
    end_s: float | None = None
    warmup_s: float | None = None
    seed: int = 0
    v_e: float = V_E_DEFAULT_MS
    #: a user's traffic (``sumo.traffic.traffic_of``; drivers ``own``): the grid's strings are
    #: its vTypes in their shares; None = the bundled paper scenarios
    traffic: dict | None = None

    def __post_init__(self) -> None:
        if self.warmup_s is not None and self.end_s is not None and self.end_s <= self.warmup_s:
            raise ValueError(f"end: must be after the warm-up ({self.warmup_s:g} s), got "
                             f"{self.end_s:g}")
        for s in self.strategies:
            if s not in STRATEGIES:
                raise ValueError(f"strategies: unknown {s!r}")
        for d in self.drivers:
            if d not in ("paper", "human", "own"):
                raise ValueError(f"drivers: must be paper, human or own, got {d!r}")
        if len(self.strategies) < 2:
            raise ValueError("strategies: an order needs at least two")
        for drv in self.drivers:  # the grid's own checks (P_CAV, R, times) before any run
            disturbance_config(self, drv)


def disturbance_config(cfg: OrdersConfig, drv: str) -> Any:
    """The disturbance grid of one driver mode (validated: a bad value raises ValueError)."""
    from platoonctl.experiments import dist_design as design

    return design.DisturbanceConfig(
        dynamics=cfg.dynamics, penetrations=cfg.penetrations, policies=cfg.strategies,
        policy_file=cfg.policy_file, policy_by_dynamics=cfg.policy_by_dynamics,
        model=cfg.model, scenarios_dir=str(design.default_scenarios_dir()),
        replications=cfg.replications, drivers=design.DriverConfig(mode=drv),
        end_s=cfg.end_s, warmup_s=cfg.warmup_s, seed=cfg.seed, v_recovery=cfg.v_e,
        traffic=cfg.traffic)


def kendall_tau(x: list[float], y: list[float]) -> float:
    """Kendall's tau-b of two equally long lists (ties count as neither)."""
    n = len(x)
    c = d = tx = ty = 0
    for i in range(n):
        for j in range(i + 1, n):
            a, b = np.sign(x[i] - x[j]), np.sign(y[i] - y[j])
            if a == 0 and b == 0:
                continue
            if a == 0:
                tx += 1
            elif b == 0:
                ty += 1
            elif a == b:
                c += 1
            else:
                d += 1
    den = np.sqrt((c + d + tx) * (c + d + ty))
    return float((c - d) / den) if den > 0 else float("nan")


def tau_undefined(x: list[float], y: list[float], x_name: str, y_name: str) -> str | None:
    """Why Kendall's tau of x and y has no value (None when it has one): a column with a NaN,
    or a constant column (every strategy the same value: no order to compare with)."""
    for vals, name in ((x, x_name), (y, y_name)):
        if len(vals) < 2:
            return "fewer than two strategies"
        if any(not np.isfinite(v) for v in vals):
            return f"{name} is not measured for every strategy (NaN)"
        if len(set(vals)) == 1:
            return (f"undefined: every strategy has the same {name} ({vals[0]:.4g}), and a "
                    "constant column has no order")
    return None


def tau_text(tau: float, reason: str | None) -> str:
    """A tau as the table and the console print it: the value, or why it has none."""
    return f"{tau:+.2f}" if reason is None else (
        reason if reason.startswith("undefined") else f"undefined: {reason}")


def run_orders(cfg: OrdersConfig, out_dir: Path, profiles: dict[str, ModelProfile],
               opts: Any) -> tuple[list[dict], list[dict]]:
    """(per-run rows, per (drivers, dynamics, p) order rows).  A run row carries the
    profile's predicted reward terms of its type order and, with PS2 in the grid, its measured
    reward vs PS2 (``dist_reward``; per cell: ``reward_rows``)."""
    from platoonctl.experiments import dist_design as design
    from platoonctl.experiments import disturbance as D
    from platoonctl.experiments.executor import run_tasks
    from platoonctl.sumo.scenario import ScenarioSpec, draw_types

    runs: list[dict] = []
    for drv in cfg.drivers:
        dcfg = disturbance_config(cfg, drv)
        base = out_dir / f"drivers_{drv}"
        items = D.make_tasks(dcfg, base)
        rep = run_tasks([t for *_, t in items], base / "cache", opts)
        for (dyn, p, pol, r, task), res in zip(items, rep.results, strict=True):
            spec = ScenarioSpec(**task.config["identity"]["scenario_spec"])
            prof = profiles[dyn]
            types, pfile = draw_types(spec), design.policy_for(dcfg, dyn)
            mcfg = MetricConfig(cfg.v_e, profile=None if prof.analytic else prof)
            gh, cap = predicted(types, pol, pfile, cfg.v_e, mcfg.profile)
            m = res["metrics"]
            flow = float(m.get("settled_flow", np.nan))
            runs.append({"drivers": drv, "dynamics": dyn, "p_cav": p, "strategy": pol,
                         "rep": r, "gh_profile": gh, "capacity_profile": cap,
                         "flow_measured": flow, "capacity_error": flow / cap - 1.0,
                         "capacity_flag": bool(not abs(flow / cap - 1.0) <= CAPACITY_TOL),
                         "speed_sd_int_x": m["int_x"].get("speed_sd", np.nan),
                         "amp_max": m.get("amp_max", np.nan),
                         "collisions": res.get("collisions"),
                         # the run's safety flags, space-separated ("" none; None: unknown)
                         "safety_flags": None if res.get("safety_flags") is None
                         else " ".join(res["safety_flags"]),
                         **predicted_terms(types, pol, pfile, mcfg)})
    # the reward measured in SUMO, per replication vs PS2 (nothing added without PS2)
    add_measured(runs, REWARD_CELL, flow="flow_measured", sd="speed_sd_int_x")
    return runs, order_rows(runs, cfg, profiles)


def order_rows(runs: list[dict], cfg: OrdersConfig,
               profiles: dict[str, ModelProfile]) -> list[dict]:
    """Per (drivers, dynamics, P_CAV): each strategy's means over the replications (G_h and
    capacity predicted, speed SD, amplification and flow measured, (c)'s miss and flag) and
    (d)'s Kendall taus."""
    orders = []
    keys = sorted({(r["drivers"], r["dynamics"], r["p_cav"]) for r in runs})
    for drv, dyn, p in keys:
        rows = [r for r in runs if (r["drivers"], r["dynamics"], r["p_cav"]) == (drv, dyn, p)]
        means = {}
        for s in cfg.strategies:
            sub = [r for r in rows if r["strategy"] == s]
            sd = np.array([r["speed_sd_int_x"] for r in sub], dtype=float)
            half = (1.96 * sd.std(ddof=1) / np.sqrt(len(sd))) if len(sd) > 1 else np.nan
            means[s] = {"gh": float(np.mean([r["gh_profile"] for r in sub])),
                        "cap": float(np.mean([r["capacity_profile"] for r in sub])),
                        "sd": float(sd.mean()), "sd_half": float(half),
                        "amp": float(np.nanmean([r["amp_max"] for r in sub])),
                        "flow": float(np.nanmean([r["flow_measured"] for r in sub])),
                        # replications with a safety flag (docs/metrics.md, Safety flags)
                        "safety_flagged": sum(bool(r.get("safety_flags")) for r in sub)}
            m = means[s]
            m["miss"] = m["flow"] / m["cap"] - 1.0
            m["flag"] = bool(not abs(m["miss"]) <= CAPACITY_TOL)  # NaN flow: flagged too
        ss = list(cfg.strategies)
        gh = [means[s]["gh"] for s in ss]
        sd, amp = [-means[s]["sd"] for s in ss], [-means[s]["amp"] for s in ss]
        orders.append({"drivers": drv, "dynamics": dyn, "p_cav": p,
                       "profile": profiles[dyn].name,
                       "tau_gh_sd": kendall_tau(gh, sd), "tau_gh_amp": kendall_tau(gh, amp),
                       # None, or why the tau has no value (a constant column, a NaN)
                       "tau_gh_sd_undefined": tau_undefined(gh, sd, "G_h", "mean speed SD"),
                       "tau_gh_amp_undefined": tau_undefined(
                           gh, amp, "G_h", "mean max amplification"),
                       "replications": cfg.replications,
                       **{f"{k}_{s}": means[s][k] for s in ss for k in means[s]}})
    return orders


def capacity_flags(orders: list[dict], strategies: tuple[str, ...]) -> list[dict]:
    """(c)'s flags: one row per (drivers, dynamics, P_CAV, strategy) whose mean settled flow
    misses the profile's capacity of its topology by more than CAPACITY_TOL."""
    return [{"drivers": o["drivers"], "dynamics": o["dynamics"], "p_cav": o["p_cav"],
             "profile": o["profile"], "strategy": s, "capacity_profile": o[f"cap_{s}"],
             "flow_measured": o[f"flow_{s}"], "miss": o[f"miss_{s}"]}
            for o in orders for s in strategies if o[f"flag_{s}"]]


def throughput_json(orders: list[dict], strategies: tuple[str, ...]) -> dict:
    """throughput.json: every (c) cell with its miss and flag, and the flagged ones."""
    cells = [{"drivers": o["drivers"], "dynamics": o["dynamics"], "p_cav": o["p_cav"],
              "profile": o["profile"], "strategy": s, "replications": o["replications"],
              "capacity_profile": o[f"cap_{s}"], "flow_measured": o[f"flow_{s}"],
              "miss": o[f"miss_{s}"], "flagged": o[f"flag_{s}"]}
             for o in orders for s in strategies]
    return {"tolerance": CAPACITY_TOL, "cells": cells,
            "flagged": capacity_flags(orders, strategies)}


def reward_rows(runs: list[dict], strategies: tuple[str, ...]) -> list[dict]:
    """The measured reward beside the predicted one per drivers x dynamics x penetration x
    strategy (``dist_reward.cell_rows``; empty without PS2 in the grid)."""
    from platoonctl.experiments.dist_reward import BASELINE, cell_rows

    if BASELINE not in strategies:
        return []
    return cell_rows(runs, REWARD_CELL, strategies)


def reward_markdown(rewards: list[dict], strategies: tuple[str, ...],
                    profiles: dict[str, ModelProfile], v_e: float) -> str:
    from platoonctl.experiments.dist_reward import markdown, no_baseline_note

    ctx = ("the profile of each dynamics (" + ", ".join(f"{d} <- `{p.name}`"
                                                       for d, p in profiles.items())
           + f") at v_e = {v_e:g} m/s")
    return markdown(rewards, REWARD_CELL, "(e) the reward measured in SUMO beside the "
                    "profile's prediction", ctx, no_baseline_note(strategies), level="##")


def throughput_markdown(orders: list[dict], strategies: tuple[str, ...]) -> str:
    lines = ["## (c) throughput: the settled string's flow beside the profile's capacity", "",
             "Flow = 3600 x mean speed / mean front-to-front spacing of the followers in the "
             "10 s before the disturbance (the string has formed its platoons and settled at "
             "v_e); capacity = the profile's on the strategy's analytic topology of the same "
             "type order (the topology the controller forms at equilibrium).  Cells: capacity "
             f"/ measured flow [veh/h] (error); **FLAG**: off by more than "
             f"{100 * CAPACITY_TOL:g} %.", "",
             "| drivers | dynamics | P_CAV | " + " | ".join(strategies) + " |",
             "|---|---|---|" + "---|" * len(strategies)]
    for o in orders:
        cells = " | ".join(f"{o[f'cap_{s}']:.0f} / {o[f'flow_{s}']:.0f} "
                           f"({100 * o[f'miss_{s}']:+.1f} %)"
                           + (" **FLAG**" if o[f"flag_{s}"] else "")
                           for s in strategies)
        lines.append(f"| {o['drivers']} | {o['dynamics']} ({o['profile']}) | {o['p_cav']:g} | "
                     f"{cells} |")
    flags = capacity_flags(orders, strategies)
    lines.append("")
    if flags:
        lines.append(f"Flagged (settled flow off the profile's capacity of the topology it "
                     f"forms by more than {100 * CAPACITY_TOL:g} %): " + "; ".join(
                         f"{f['strategy']} ({f['drivers']} drivers, {f['dynamics']}, P_CAV "
                         f"{f['p_cav']:g}: {100 * f['miss']:+.2f} %)" for f in flags) + ".")
    else:
        lines.append(f"No strategy's settled flow is off its capacity by more than "
                     f"{100 * CAPACITY_TOL:g} %.")
    return "\n".join(lines) + "\n"


def orders_markdown(orders: list[dict], strategies: tuple[str, ...]) -> str:
    lines = ["## (d) strategy order: the profile's G_h beside SUMO's measured speed SD", "",
             "Kendall tau over the strategies between the profile's mean G_h and the measured "
             "mean leader-excluded integrated speed SD (sign flipped: +1 = same order). "
             "Per strategy: G_h / capacity [veh/h] predicted, speed SD [m/s*s] measured "
             "(mean ± 95 % CI half-width over replications).", "",
             "| drivers | dynamics | P_CAV | tau (SD) | tau (amplification) | "
             + " | ".join(strategies) + " |",
             "|---|---|---|---|---|" + "---|" * len(strategies)]
    for o in orders:
        cells = " | ".join(f"{o[f'gh_{s}']:+.3f} / {o[f'cap_{s}']:.0f} / "
                           f"{o[f'sd_{s}']:.2f} ± {o[f'sd_half_{s}']:.2f}" for s in strategies)
        lines.append(f"| {o['drivers']} | {o['dynamics']} ({o['profile']}) | {o['p_cav']:g} | "
                     f"{tau_text(o['tau_gh_sd'], o.get('tau_gh_sd_undefined'))} | "
                     f"{tau_text(o['tau_gh_amp'], o.get('tau_gh_amp_undefined'))} | {cells} |")
    return "\n".join(lines) + "\n"
