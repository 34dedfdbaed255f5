"""What the model profile of a dynamics predicts for the disturbance grid, beside what SUMO
measured: per penetration and strategy, the analytic G_h and capacity of the topology each
strategy forms on each replication's own type order (``predicted``: the paper's model
for ``paper`` dynamics, the built-in ``sumo`` profile for ``sumo``), and the measured
leader-excluded integrated speed SD of the same runs.

A prediction is a model number, not a measurement: it says which strategy the profile expects
to be more stable (G_h higher = more stable) and how much capacity it gives up; the measured
column says what SUMO did.  ``predicted_<dyn>.csv`` and a markdown section of the tables.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    capacity_from_counts,
    gh_from_counts,
    pattern_counts,
)
from platoonctl.core.profile import ModelProfile
from platoonctl.core.topology import Scheme, Topology, TopologyConfig, build_topology
from platoonctl.experiments import stats
from platoonctl.experiments.dist_design import base_spec, oracle_model, policy_for, run_identity
from platoonctl.experiments.dist_metrics import values

#: the measured quantity set beside the predictions (leader-excluded, integrated)
MEASURED = ("int_x", "speed_sd")
#: the strategies compared with PS1 / PS2 (the learned policy and the upper reference)
CHALLENGERS = ("drl", "oracle")


def _profile(dyn: str, cfg: Any) -> Any:
    """The profile of a dynamics' predictions (None: the paper's model), the one its oracle
    runs optimise (``dist_design.oracle_model``)."""
    if dyn == "paper":
        return None
    from platoonctl.core.profile import resolve_profile

    return resolve_profile(oracle_model(cfg, dyn))


def analytic_topology(types: np.ndarray, strategy: str, policy_file: str | None,
                      mcfg: MetricConfig) -> Topology | None:
    """The topology a strategy forms on one type order in the analytic model at ``mcfg.v_e``
    (PS1, PS2; none = PS2's rules with nobody joining; drl = the policy's own decision rounds,
    ``bridge._drl_rollout``; oracle = the optimum of ``mcfg``'s objective); None for a
    strategy without an analytic counterpart here.

    Under a calibrated profile the topology is the one the SUMO controller forms at
    equilibrium (``core.equilibrium``): PS1 / PS2 / none / oracle range-checked on the road
    before any platoon forms, the DRL's rounds each on the last topology's equilibrium."""
    from platoonctl.experiments.bridge import _drl_rollout, _oracle

    t = np.asarray(types, dtype=np.int8)[None, :]
    cfg = TopologyConfig()
    v_e = mcfg.v_e
    sp = mcfg.loose_spacing(t)
    if strategy in ("ps1", "ps2"):
        return build_topology(t, None, replace(cfg, scheme=Scheme(strategy)), v_e=v_e,
                              spacing_m=sp)
    if strategy == "none":
        return build_topology(t, np.zeros_like(t), cfg, v_e=v_e, spacing_m=sp)
    if strategy == "oracle":
        return build_topology(t, _oracle(t, cfg, mcfg, RewardConfig()), cfg, v_e=v_e,
                              spacing_m=sp)
    if strategy == "drl":
        assert policy_file is not None
        return _drl_rollout(t, policy_file, cfg, v_e, mcfg.calibrated)[0]
    return None


def predicted(types: np.ndarray, strategy: str, policy_file: str | None, v_e: float,
              profile: ModelProfile | None) -> tuple[float, float]:
    """(G_h, capacity [veh/h]) of the strategy's analytic topology on one type order (NaN for
    a strategy without one; ``analytic_topology``)."""
    mc = MetricConfig(v_e, profile=profile)
    topo = analytic_topology(types, strategy, policy_file, mc)
    if topo is None:
        return float("nan"), float("nan")
    counts = pattern_counts(topo.pattern)
    return float(gh_from_counts(counts, mc)[0]), float(capacity_from_counts(counts, mc)[0])


def type_orders(cfg: Any, dyn: str, p: float) -> list[np.ndarray]:
    """Each replication's type order at penetration ``p`` (the scenario its runs drive;
    shared by the strategies), in replication order."""
    from platoonctl.sumo.scenario import ScenarioSpec, draw_types

    spec0, _sha = base_spec(cfg, p)
    return [draw_types(ScenarioSpec(**run_identity(cfg, dyn, p, rep, "ps2", spec0, "", None,
                                                   {})["scenario_spec"]))
            for rep in range(cfg.replications)]


def prediction_rows(sub: dict, cfg: Any, dyn: str) -> list[dict[str, Any]]:
    """One row per (penetration, strategy): predicted G_h and capacity (mean over the
    replications' type orders) and the measured SD, with DRL's and the oracle's changes vs
    PS1 / PS2."""
    prof = _profile(dyn, cfg)
    pfile = policy_for(cfg, dyn) if "drl" in cfg.policies else None
    rows: list[dict[str, Any]] = []
    for p in cfg.penetrations:
        orders = type_orders(cfg, dyn, p)
        pred: dict[str, np.ndarray] = {}
        meas: dict[str, list[float]] = {}
        for s in cfg.policies:
            # the scenarios drive at v_recovery: it is the analytic model's v_e of the prediction
            gc = np.array([predicted(t, s, pfile, cfg.v_recovery, prof) for t in orders])
            pred[s] = gc
            meas[s] = values(sub.get((p, s), []), *MEASURED) if (p, s) in sub else []
        for s in cfg.policies:
            gh, cap = pred[s][:, 0], pred[s][:, 1]
            row: dict[str, Any] = {"dynamics": dyn, "p_cav": p, "strategy": s,
                                   "profile": "paper" if prof is None else prof.name,
                                   "gh_predicted": float(gh.mean()),
                                   "capacity_predicted_veh_h": float(cap.mean()),
                                   "speed_sd_int_x_measured": float(np.nanmean(meas[s]))
                                   if meas[s] else float("nan")}
            for ref in ("ps1", "ps2"):
                if s not in CHALLENGERS or ref not in pred:
                    continue
                row[f"gh_vs_{ref}_pct"] = float(
                    (gh.mean() - pred[ref][:, 0].mean()) / abs(pred[ref][:, 0].mean()) * 100)
                row[f"capacity_vs_{ref}_pct"] = float(
                    (cap.mean() - pred[ref][:, 1].mean()) / pred[ref][:, 1].mean() * 100)
                if meas[s] and meas[ref]:
                    pr = stats.paired(meas[s], meas[ref])
                    row[f"sd_vs_{ref}_pct"] = float(pr.pct)
                    row[f"sd_vs_{ref}_p"] = float(pr.p)
            rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]], dyn: str) -> str:
    if not rows:
        return ""
    lines = [f"\n### What the profile predicts beside what SUMO measured ({dyn} dynamics)\n",
             f"Profile `{rows[0]['profile']}`: G_h (higher = more stable) and capacity of the "
             "topology each strategy forms on each replication's type order, mean over "
             "replications; measured: leader-excluded integrated speed SD (mean over "
             "replications), DRL and the oracle vs reference paired by replication.\n",
             "| P_CAV | strategy | G_h predicted | capacity predicted [veh/h] | "
             "G_h vs PS1 / PS2 | capacity vs PS1 / PS2 | speed SD measured | "
             "SD vs PS1 / PS2 (p) |", "|---|---|---|---|---|---|---|---|"]

    def pct(r: dict, k: str) -> str:
        v = r.get(k)
        return "–" if v is None or not np.isfinite(v) else f"{v:+.1f} %"

    def pp(r: dict, k: str) -> str:
        v = r.get(k)
        return "" if v is None or not np.isfinite(v) else f" ({v:.3f})"

    for r in rows:
        d = r["strategy"] in CHALLENGERS
        lines.append(
            f"| {r['p_cav']:g} | {r['strategy'].upper()} | {r['gh_predicted']:.3f} | "
            f"{r['capacity_predicted_veh_h']:.0f} | "
            + (f"{pct(r, 'gh_vs_ps1_pct')} / {pct(r, 'gh_vs_ps2_pct')}" if d else "")
            + " | " + (f"{pct(r, 'capacity_vs_ps1_pct')} / {pct(r, 'capacity_vs_ps2_pct')}"
                       if d else "")
            + f" | {r['speed_sd_int_x_measured']:.4g} | "
            + (f"{pct(r, 'sd_vs_ps1_pct')}{pp(r, 'sd_vs_ps1_p')} / "
               f"{pct(r, 'sd_vs_ps2_pct')}{pp(r, 'sd_vs_ps2_p')}" if d else "") + " |")
    return "\n".join(lines) + "\n"
