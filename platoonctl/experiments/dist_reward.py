"""The reward, measured in SUMO (issue 26), beside the model profile's prediction.

Per cell (a penetration of the disturbance grid; drivers x dynamics x penetration of validate's
grid) and strategy s, replication r (one type order and SUMO seed, shared by every strategy):

- measured: ΔF_r = 100 (F_s,r - F_PS2,r) / F_PS2,r, the settled flow's change vs PS2 [%]
  (``dist_metrics.settled_flow``: the followers' flow in the 10 s before the disturbance), and
  ΔSD_r, the same of the leader-excluded integrated speed SD (``int_x`` ``speed_sd``); the
  measured reward m_r = w_capacity ΔF_r + w_stability (-ΔSD_r) with RewardConfig's weights
  (a lower speed SD is SUMO's counterpart of a higher G_h).  Mean and 95 % Student-t CI over
  the replications of the per-replication m_r (so the CI is paired: every m_r compares two
  runs of one type order and SUMO seed), paired t-test p of H0 mean m = 0.  PS2's own m_r is
  exactly 0.
- predicted: ``reward_terms`` of the topology s forms analytically on replication r's type
  order (``dist_predict.analytic_topology``: the DRL policy's own decision rounds) against PS2
  on the same order, with ``MetricConfig(v_e, profile)`` of the run's v_e and the profile of
  the dynamics and the scale ``mcfg.stability_scale(G_h(PS2))``.  The compared number is its
  capacity and stability part (``reward_terms`` with w_penalty = 0: the measured reward has no
  penalty term), mean over the replications with a finite measurement; the full reward with
  the capacity penalty and the share of penalised orders are reported beside it.
- mark (``mark``): only where the measurement is resolved (n >= 2 and its CI excludes 0):
  ``sign`` when sign(predicted) != sign(measured mean) (a prediction of exactly 0 included),
  else ``magnitude`` when predicted / measured lies outside [0.5, 2]; else ``agrees``.  Not
  resolved: ``unresolved``; no analytic counterpart: ``no prediction``; PS2: ``baseline``.

Pure numpy + the core: the rows are computed from task results, nothing here runs SUMO.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    reward_terms,
    sequence_metrics,
)
from platoonctl.experiments import stats

BASELINE = "ps2"
#: predicted / measured outside this closed band is marked (where the measurement is resolved)
RATIO_BAND = (0.5, 2.0)
#: verdicts that mark a prediction
MARKED = ("sign", "magnitude")
#: the per-replication columns ``add_measured`` writes
MEASURED_COLS = ("d_flow_pct", "d_sd_pct", "reward_measured")
#: the per-replication columns ``predicted_terms`` returns
PREDICTED_COLS = ("reward_predicted", "reward_predicted_full", "r_capacity_predicted",
                  "r_stability_predicted", "r_penalty_predicted")


def no_baseline_note(strategies: Sequence[str]) -> str | None:
    """The note when PS2 is not among ``strategies`` (no measured reward then), else None."""
    if BASELINE in strategies:
        return None
    return ("PS2 is not in the grid: the measured reward (its baseline is PS2 on the same "
            "replication) and its prediction are skipped; add ps2 to the strategies.")


def pct_change(a: float | None, b: float | None) -> float:
    """100 (a - b) / b; NaN when either is missing or not finite, or b is 0."""
    if a is None or b is None:
        return math.nan
    a, b = float(a), float(b)
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0.0:
        return math.nan
    return (a - b) / b * 100.0


def measured_reward(d_flow_pct: float, d_sd_pct: float, rcfg: RewardConfig) -> float:
    """w_capacity ΔF + w_stability (-ΔSD) [%] of one replication."""
    return rcfg.w_capacity * d_flow_pct + rcfg.w_stability * (-d_sd_pct)


# --------------------------------------------------------------------------- per replication


def add_measured(rows: list[dict[str, Any]], cell: tuple[str, ...], *, flow: str, sd: str,
                 rcfg: RewardConfig | None = None) -> bool:
    """Add ``MEASURED_COLS`` to each row (one per cell x strategy x replication, keys
    ``strategy`` and ``rep``) against the PS2 row of its cell and replication; ``flow`` and
    ``sd`` name the measured columns.  NaN where that PS2 row or a value is missing.  Nothing
    added (False) when no row is PS2's."""
    rcfg = rcfg or RewardConfig()
    base = {(*(r[k] for k in cell), r["rep"]): r for r in rows if r["strategy"] == BASELINE}
    if not base:
        return False
    for r in rows:
        b = base.get((*(r[k] for k in cell), r["rep"]))
        df = pct_change(r.get(flow), b.get(flow)) if b is not None else math.nan
        ds = pct_change(r.get(sd), b.get(sd)) if b is not None else math.nan
        r["d_flow_pct"], r["d_sd_pct"] = df, ds
        r["reward_measured"] = measured_reward(df, ds, rcfg)
    return True


def predicted_terms(types: np.ndarray, strategy: str, policy_file: str | None,
                    mcfg: MetricConfig, rcfg: RewardConfig | None = None) -> dict[str, float]:
    """``PREDICTED_COLS`` of one type order: ``reward_terms`` of the strategy's analytic
    topology vs PS2 on the same order (NaN without an analytic counterpart)."""
    from platoonctl.experiments.dist_predict import analytic_topology

    rcfg = rcfg or RewardConfig()
    topo = analytic_topology(types, strategy, policy_file, mcfg)
    if topo is None:
        return dict.fromkeys(PREDICTED_COLS, math.nan)
    ps2 = analytic_topology(types, "ps2", None, mcfg)  # the same road's range checks
    assert ps2 is not None
    base = sequence_metrics(ps2, mcfg)
    m = sequence_metrics(topo, mcfg)
    scale = mcfg.stability_scale(base.gh)
    full = reward_terms(m.capacity, m.gh, base.capacity, base.gh, rcfg, scale=scale)
    part = reward_terms(m.capacity, m.gh, base.capacity, base.gh, replace(rcfg, w_penalty=0.0),
                        scale=scale)
    return {"reward_predicted": float(part.reward[0]), "reward_predicted_full": float(full.reward[0]),
            "r_capacity_predicted": float(full.r_capacity[0]),
            "r_stability_predicted": float(full.r_stability[0]),
            "r_penalty_predicted": float(full.r_penalty[0])}


# --------------------------------------------------------------------------- per cell


def resolved(ci: stats.CI) -> bool:
    """The measurement is resolved: n >= 2 and its CI excludes 0."""
    return ci.n >= 2 and math.isfinite(ci.lo) and math.isfinite(ci.hi) and (ci.lo > 0 or ci.hi < 0)


def mark(predicted: float, ci: stats.CI) -> str:
    """The verdict on a prediction beside its measurement (module docstring)."""
    if not math.isfinite(predicted):
        return "no prediction"
    if not resolved(ci):
        return "unresolved"
    if np.sign(predicted) != np.sign(ci.mean):
        return "sign"
    lo, hi = RATIO_BAND
    return "agrees" if lo <= predicted / ci.mean <= hi else "magnitude"


def _ci_cols(prefix: str, x: Sequence[float]) -> dict[str, float]:
    c = stats.mean_ci(x)
    return {f"{prefix}.mean": c.mean, f"{prefix}.lo": c.lo, f"{prefix}.hi": c.hi,
            f"{prefix}.ci": c.half}


def cell_rows(rows: list[dict[str, Any]], cell: tuple[str, ...],
              strategies: Sequence[str]) -> list[dict[str, Any]]:
    """One row per cell x strategy from the per-replication rows (``add_measured`` and
    ``predicted_terms`` columns): the measured components and reward with their CIs, the
    predicted reward over the same replications, their ratio and the verdict."""
    out = []
    keys = list(dict.fromkeys(tuple(r[k] for k in cell) for r in rows))
    for key in keys:
        for s in strategies:
            reps = sorted((r for r in rows if r["strategy"] == s
                           and tuple(r[k] for k in cell) == key), key=lambda r: r["rep"])
            if not reps:
                continue
            m = np.array([r.get("reward_measured", math.nan) for r in reps], dtype=np.float64)
            ok = np.isfinite(m)
            c = stats.mean_ci(m)
            use = [r for r, o in zip(reps, ok, strict=True) if o] or reps
            pred = {k: float(np.mean([r.get(k, math.nan) for r in use])) for k in PREDICTED_COLS}
            row: dict[str, Any] = dict(zip(cell, key, strict=True)) | {
                "strategy": s, "replications": int(ok.sum()),
                **_ci_cols("d_flow_pct", [r.get("d_flow_pct", math.nan) for r in reps]),
                **_ci_cols("d_sd_pct", [r.get("d_sd_pct", math.nan) for r in reps]),
                **_ci_cols("reward_measured", m),
                "reward_measured.p": stats.paired_p(m[ok]),
                **pred,
                "penalised_share": float(np.mean([r.get("r_penalty_predicted") == -1.0
                                                  for r in use])),
            }
            row["ratio"] = (pred["reward_predicted"] / c.mean if c.n and c.mean != 0
                            else math.nan)
            row["resolved"] = resolved(c)
            row["verdict"] = "baseline" if s == BASELINE else mark(pred["reward_predicted"], c)
            row["marked"] = row["verdict"] in MARKED
            out.append(row)
    return out


# --------------------------------------------------------------------------- disturbance grid


def disturbance_rows(sub: dict, cfg: Any, dyn: str, rcfg: RewardConfig | None = None
                     ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], str | None]:
    """(per-replication rows, per penetration x strategy rows, note) of one dynamics of the
    disturbance grid (``sub``: (p, strategy) -> task results).  v_e is the runs' (the
    scenarios drive at ``v_recovery``), the profile the dynamics' (``dist_predict._profile``)."""
    from platoonctl.experiments.dist_design import policy_for
    from platoonctl.experiments.dist_metrics import by_rep
    from platoonctl.experiments.dist_predict import _profile, type_orders

    note = no_baseline_note(cfg.policies)
    if note:
        return [], [], note
    rcfg = rcfg or RewardConfig()
    prof = _profile(dyn, cfg)
    mcfg = MetricConfig(cfg.v_recovery, profile=prof)
    pfile = policy_for(cfg, dyn) if "drl" in cfg.policies else None
    reps: list[dict[str, Any]] = []
    for p in cfg.penetrations:
        orders = type_orders(cfg, dyn, p)
        for s in cfg.policies:
            for r in by_rep(sub.get((p, s), [])):
                m = r.get("metrics") or {}
                reps.append({"dynamics": dyn, "p_cav": p, "strategy": s, "rep": r["rep"],
                             "settled_flow_veh_h": m.get("settled_flow", math.nan),
                             "speed_sd_int_x": (m.get("int_x") or {}).get("speed_sd", math.nan),
                             **predicted_terms(orders[r["rep"]], s, pfile, mcfg, rcfg)})
    add_measured(reps, ("p_cav",), flow="settled_flow_veh_h", sd="speed_sd_int_x", rcfg=rcfg)
    rows = cell_rows(reps, ("p_cav",), cfg.policies)
    for r in rows:
        r |= {"dynamics": dyn, "profile": "paper" if prof is None else prof.name,
              "v_e": cfg.v_recovery, "w_capacity": rcfg.w_capacity,
              "w_stability": rcfg.w_stability}
    return reps, rows, None


def context(profile: str, v_e: float) -> str:
    return f"profile `{profile}` at v_e = {v_e:g} m/s"


# --------------------------------------------------------------------------- words


def _pm(row: dict[str, Any], k: str) -> str:
    m, lo, hi = row[f"{k}.mean"], row[f"{k}.lo"], row[f"{k}.hi"]
    if not math.isfinite(m):
        return "–"
    return f"{m:+.2f}" + (f" [{lo:+.2f}, {hi:+.2f}]" if math.isfinite(lo) else "")


def _num(v: Any, fmt: str = "+.2f") -> str:
    return format(v, fmt) if isinstance(v, int | float) and math.isfinite(v) else "–"


def _verdict(row: dict[str, Any]) -> str:
    v = row["verdict"]
    return f"**{v}**" if v in MARKED else v


#: markdown headers of the cell columns
HEADERS = {"p_cav": "P_CAV"}


def markdown(rows: list[dict[str, Any]], cell: tuple[str, ...], title: str, context: str,
             note: str | None = None, rcfg: RewardConfig | None = None,
             level: str = "###") -> str:
    """A readable table of ``cell_rows`` (``context``: the profile and v_e in words)."""
    rcfg = rcfg or RewardConfig()
    lines = [f"\n{level} {title}\n",
             f"Measured reward m = {rcfg.w_capacity:g} ΔF + {rcfg.w_stability:g} (−ΔSD) [%] per "
             "replication, vs PS2 on the same type order and SUMO seed (ΔF: settled flow, "
             "followers, 10 s before the disturbance; ΔSD: leader-excluded integrated speed "
             "SD); mean [95 % t CI] over replications. Predicted: `reward_terms` of the "
             "strategy's analytic topology vs PS2 on the same orders without the capacity "
             f"penalty ({context}), its terms r_cap (the counterpart of ΔF) and r_stab (of "
             "−ΔSD), and the full reward with the penalty and the share of penalised orders. "
             "Marked (**bold**) where the measured CI excludes 0 and the prediction's "
             f"sign differs or predicted/measured is outside [{RATIO_BAND[0]:g}, "
             f"{RATIO_BAND[1]:g}].\n"]
    if note:
        return "\n".join(lines + [f"> {note}\n"])
    if not rows:
        return ""
    hdr = [*(HEADERS.get(k, k) for k in cell), "strategy", "R", "ΔF [%]", "ΔSD [%]",
           "measured reward [%]", "p", "predicted r_cap / r_stab [%]", "predicted reward [%]",
           "full (penalised share)", "predicted/measured", "verdict"]
    lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for r in rows:
        cells = [f"{r[k]:g}" if isinstance(r[k], float) else str(r[k]) for k in cell]
        cells += [r["strategy"].upper(), str(r["replications"]), _pm(r, "d_flow_pct"),
                  _pm(r, "d_sd_pct"), _pm(r, "reward_measured"),
                  stats.fmt_p(r["reward_measured.p"]),
                  f"{_num(r['r_capacity_predicted'])} / {_num(r['r_stability_predicted'])}",
                  _num(r["reward_predicted"]),
                  f"{_num(r['reward_predicted_full'])} ({_num(r['penalised_share'], '.0%')})",
                  _num(r["ratio"], ".2f"), _verdict(r)]
        lines.append("| " + " | ".join(cells) + " |")
    n_res = sum(r["resolved"] and r["verdict"] != "baseline" for r in rows)
    n_mark = sum(r["marked"] for r in rows)
    lines.append(f"\n{n_res} measured rewards resolved (CI excludes 0), {n_mark} predictions "
                 "marked.\n")
    return "\n".join(lines) + "\n"
