"""The SUMO-fine-tuned policy against the analytic-only one on issue 26's reporting stream.

    python tools/ft_report.py FT_OUT [--ref results/experiments/issue26_report] [--md F] [--csv F]

FT_OUT is an ``experiment disturbance --policies drl --policy FT --seed 202 -R 10
--penetrations 0.2,0.3,0.4 --dynamics sumo --drivers paper`` folder: its cache holds each
run's settled flow and leader-excluded integrated speed SD.  The PS2, PS1 and analytic-only
(``drl-sumo-analytic``) runs of the same replications (type orders 202001 + r, SUMO seeds
202042 + r) are the committed ones of issue 26 (``--ref``: ``reward_runs_sumo.csv`` of
``sumo_deterministic_analytic_thresholds/``; ``drl-sumo`` from ``sumo_deterministic/``).
Per P_CAV: each policy's measured reward vs PS2 (0.5 ΔF + 0.5 (−ΔSD) [%], paired by
replication), mean and 95 % t-CI; fine-tuned − analytic-only, paired by replication, with its
CI and paired t-test p; the flow and SD changes vs PS2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.core.analytic_metrics import RewardConfig  # noqa: E402
from platoonctl.experiments.dist_reward import measured_reward, pct_change  # noqa: E402
from platoonctl.experiments.stats import mean_ci, paired_p  # noqa: E402


def ft_runs(out: Path) -> pd.DataFrame:
    """(p_cav, rep, settled flow, integrated SD) of the fine-tuned policy's runs (the cache)."""
    rows = []
    for f in sorted((out / "cache").glob("*.json")):
        rec = json.loads(f.read_text())
        cfg, res = rec.get("config", {}), rec.get("result", {})
        if cfg.get("identity", {}).get("policy") != "drl":
            continue
        m = res.get("metrics") or {}
        rows.append({"p_cav": float(cfg["p_cav"]), "rep": int(cfg["rep"]),
                     "settled_flow_veh_h": m.get("settled_flow", np.nan),
                     "speed_sd_int_x": (m.get("int_x") or {}).get("speed_sd", np.nan)})
    return pd.DataFrame(rows)


def _ci(x: np.ndarray) -> tuple[float, float, float]:
    c = mean_ci(np.asarray(x, dtype=float))
    return c.mean, c.lo, c.hi


def _fmt(t: tuple[float, float, float]) -> str:
    return f"{t[0]:+.2f} [{t[1]:+.2f}, {t[2]:+.2f}]"


def table(ft: pd.DataFrame, ref: pd.DataFrame, shipped: pd.DataFrame) -> list[dict]:
    rcfg = RewardConfig()
    out = []
    for p in sorted(ft["p_cav"].unique()):
        f = ft[ft["p_cav"] == p].set_index("rep")
        base = ref[(ref["p_cav"] == p) & (ref["strategy"] == "ps2")].set_index("rep")
        ana = ref[(ref["p_cav"] == p) & (ref["strategy"] == "drl")].set_index("rep")
        ps1 = ref[(ref["p_cav"] == p) & (ref["strategy"] == "ps1")].set_index("rep")
        shp = shipped[(shipped["p_cav"] == p) & (shipped["strategy"] == "drl")].set_index("rep")
        reps = sorted(set(f.index) & set(base.index) & set(ana.index))
        df = np.array([pct_change(f.loc[r, "settled_flow_veh_h"],
                                  base.loc[r, "settled_flow_veh_h"]) for r in reps])
        ds = np.array([pct_change(f.loc[r, "speed_sd_int_x"], base.loc[r, "speed_sd_int_x"])
                       for r in reps])
        m_ft = np.array([measured_reward(a, b, rcfg) for a, b in zip(df, ds, strict=True)])
        m_an = ana.loc[reps, "reward_measured"].to_numpy(float)
        diff = m_ft - m_an
        row = {"p_cav": p, "replications": len(reps),
               "ft": _ci(m_ft), "analytic": _ci(m_an),
               "shipped": _ci(shp.loc[[r for r in reps if r in shp.index],
                                      "reward_measured"].to_numpy(float)),
               "ps1": _ci(ps1.loc[reps, "reward_measured"].to_numpy(float)),
               "ft_minus_analytic": _ci(diff), "ft_minus_analytic_p": paired_p(diff),
               "ft_d_flow": _ci(df), "ft_d_sd": _ci(ds),
               "analytic_d_flow": _ci(ana.loc[reps, "d_flow_pct"].to_numpy(float)),
               "analytic_d_sd": _ci(ana.loc[reps, "d_sd_pct"].to_numpy(float))}
        row["resolved_gain"] = bool(row["ft_minus_analytic"][1] > 0)
        out.append(row)
    return out


def markdown(rows: list[dict], label: str) -> str:
    hdr = ("| P_CAV | R | fine-tuned reward [%] | analytic-only (drl-sumo-analytic) [%] | "
           "fine-tuned − analytic-only (paired) | p | shipped drl-sumo [%] | PS1 [%] | "
           "fine-tuned ΔF / ΔSD vs PS2 [%] | analytic-only ΔF / ΔSD [%] |\n"
           "|---|---|---|---|---|---|---|---|---|---|")
    lines = [f"**{label}** — measured reward = 0.5 ΔF + 0.5 (−ΔSD) vs PS2 on the same type "
             "order and SUMO seed, mean [95 % t-CI] over replications\n", hdr]
    for r in rows:
        lines.append(
            f"| {r['p_cav']:g} | {r['replications']} | {_fmt(r['ft'])} | {_fmt(r['analytic'])} "
            f"| {_fmt(r['ft_minus_analytic'])} | {r['ft_minus_analytic_p']:.2g} | "
            f"{_fmt(r['shipped'])} | {_fmt(r['ps1'])} | {r['ft_d_flow'][0]:+.2f} / "
            f"{r['ft_d_sd'][0]:+.2f} | {r['analytic_d_flow'][0]:+.2f} / "
            f"{r['analytic_d_sd'][0]:+.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ft_out", type=Path)
    ap.add_argument("--ref", type=Path, default=ROOT / "results/experiments/issue26_report")
    ap.add_argument("--label", default="sumo dynamics, deterministic drivers, seed 202")
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--csv", type=Path, default=None)
    a = ap.parse_args()
    ref = pd.read_csv(a.ref / "sumo_deterministic_analytic_thresholds" / "reward_runs_sumo.csv")
    shipped = pd.read_csv(a.ref / "sumo_deterministic" / "reward_runs_sumo.csv")
    ft = ft_runs(a.ft_out)
    if ft.empty:
        sys.exit(f"ft_report: no fine-tuned runs in {a.ft_out}/cache")
    rows = table(ft, ref, shipped)
    md = markdown(rows, a.label)
    print(md)
    if a.md:
        a.md.write_text(md)
    if a.csv:
        flat = [{k: (v if not isinstance(v, tuple) else v[0]) for k, v in r.items()}
                | {f"{k}.lo": v[1] for k, v in r.items() if isinstance(v, tuple)}
                | {f"{k}.hi": v[2] for k, v in r.items() if isinstance(v, tuple)} for r in rows]
        pd.DataFrame(flat).to_csv(a.csv, index=False)


if __name__ == "__main__":
    main()
