"""The reward measured in SUMO: DRL vs PS2, PS1 and the SUMO oracle, from replicated grids.

    python tools/sumo_reward.py LABEL=OUT [LABEL=OUT ...] [--md FILE] [--csv FILE]

OUT is an ``experiment disturbance --out`` folder (its ``disturbance/reward_runs_<dyn>.csv``:
one row per replication and strategy, written by ``experiments/dist_reward.py``); LABEL names
it in the tables (e.g. ``paper-drivers``).  Per dynamics x label x P_CAV:

* each strategy's measured reward vs PS2 (w_cap x flow change + w_stab x (- speed SD change),
  paired by replication: the same type order and SUMO seed), mean and 95 % t-CI;
* DRL - PS1 (paired, the difference of their rewards vs PS2 per replication) with its CI;
* DRL vs PS2 and vs PS1 on settled flow and on the leader-excluded integrated speed SD:
  paired t-tests, Holm-adjusted over those four per cell ("worse" = adjusted p < 0.05 with
  DRL on the wrong side);
* the oracle's gain over PS2 (resolved when its CI excludes 0) and the DRL's share of it.

Prints markdown; ``--csv`` writes the rows, ``--md`` the markdown.  The selection of a policy
among training seeds reads the ``score`` column (the DRL's mean measured reward over the cells).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.experiments.stats import holm, mean_ci, paired_p  # noqa: E402

ALPHA = 0.05


def _ci(x: np.ndarray) -> tuple[float, float, float]:
    c = mean_ci(np.asarray(x, dtype=float))
    return c.mean, c.lo, c.hi


def _fmt(m: float, lo: float, hi: float, nd: int = 2) -> str:
    return f"{m:+.{nd}f} [{lo:+.{nd}f}, {hi:+.{nd}f}]"


def cell_rows(runs: pd.DataFrame, label: str) -> list[dict]:
    out = []
    for (dyn, p), sub in runs.groupby(["dynamics", "p_cav"], sort=True):
        piv = {k: sub.pivot_table(index="rep", columns="strategy", values=k)
               for k in ("reward_measured", "settled_flow_veh_h", "speed_sd_int_x")}
        r = piv["reward_measured"]
        row: dict = {"label": label, "dynamics": dyn, "p_cav": float(p),
                     "replications": int(r.shape[0])}
        for s in r.columns:
            row[f"reward_{s}"], row[f"reward_{s}_lo"], row[f"reward_{s}_hi"] = _ci(r[s])
        if "drl" in r and "ps1" in r:
            d = (r["drl"] - r["ps1"]).dropna()
            row["drl_minus_ps1"], row["drl_minus_ps1_lo"], row["drl_minus_ps1_hi"] = _ci(d)
            row["drl_minus_ps1_p"] = paired_p(d.to_numpy())
        if "drl" in r and "ps2" in r:
            row["drl_minus_ps2_p"] = paired_p(r["drl"].dropna().to_numpy())
        tests = {}
        for metric, col in (("flow", "settled_flow_veh_h"), ("sd", "speed_sd_int_x")):
            v = piv[col]
            for ref in ("ps2", "ps1"):
                if "drl" in v and ref in v:
                    d = (v["drl"] - v[ref]).dropna().to_numpy()
                    pct = float(d.mean() / v[ref].mean() * 100)
                    tests[f"{metric}_vs_{ref}"] = (pct, paired_p(d))
        adj = holm([p for _, p in tests.values()]) if tests else []
        for (name, (pct, p)), pa in zip(tests.items(), adj, strict=True):
            worse = pa < ALPHA and ((pct < 0) if name.startswith("flow") else (pct > 0))
            better = pa < ALPHA and not worse
            row |= {f"{name}_pct": pct, f"{name}_p": p, f"{name}_p_holm": pa,
                    f"{name}_verdict": "worse" if worse else ("better" if better else "n.s.")}
        if "oracle" in r:
            om, olo, ohi = _ci(r["oracle"])
            row["oracle_resolved"] = bool(olo > 0 or ohi < 0)
            if "drl" in r and om > 0:  # a share of a gain only where the oracle gains
                row["drl_share_of_oracle"] = float(r["drl"].mean() / om)
        out.append(row)
    return out


def markdown(rows: list[dict]) -> str:
    strategies = [s for s in ("drl", "ps1", "oracle") if any(f"reward_{s}" in r for r in rows)]
    head = ("| dynamics | grid | P_CAV | R | " + " | ".join(
        f"{s.upper()} reward [%]" for s in strategies)
        + " | DRL − PS1 | flow DRL vs PS2 / PS1 | SD DRL vs PS2 / PS1 | DRL share of oracle |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        cells = [_fmt(r[f"reward_{s}"], r[f"reward_{s}_lo"], r[f"reward_{s}_hi"])
                 if f"reward_{s}" in r else "–" for s in strategies]
        d = (_fmt(r["drl_minus_ps1"], r["drl_minus_ps1_lo"], r["drl_minus_ps1_hi"])
             + f" (p {r['drl_minus_ps1_p']:.2g})") if "drl_minus_ps1" in r else "–"

        def t(metric: str, r: dict = r) -> str:
            return " / ".join(f"{r[f'{metric}_vs_{ref}_pct']:+.1f} % ({r[f'{metric}_vs_{ref}_verdict']})"
                              for ref in ("ps2", "ps1") if f"{metric}_vs_{ref}_pct" in r)

        share = r.get("drl_share_of_oracle")
        if share is None:
            sh = "no oracle gain" if "reward_oracle" in r else "–"
        else:
            sh = f"{share * 100:.0f} %" + ("" if r.get("oracle_resolved") else
                                           " (oracle gain unresolved)")
        lines.append(f"| {r['dynamics']} | {r['label']} | {r['p_cav']:g} | {r['replications']} | "
                     + " | ".join(cells) + f" | {d} | {t('flow')} | {t('sd')} | {sh} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grids", nargs="+", help="LABEL=OUT (an experiment disturbance --out)")
    ap.add_argument("--md", default=None, help="write the markdown here too")
    ap.add_argument("--csv", default=None, help="write the rows here")
    a = ap.parse_args(argv)
    rows: list[dict] = []
    for g in a.grids:
        label, _, out = g.partition("=")
        if not out:
            label, out = Path(g).name, g
        files = sorted((Path(out) / "disturbance").glob("reward_runs_*.csv"))
        if not files:
            print(f"sumo_reward: no disturbance/reward_runs_*.csv under {out}", file=sys.stderr)
            return 2
        for f in files:
            rows += cell_rows(pd.read_csv(f), label)
    md = markdown(rows)
    scores = [r["reward_drl"] for r in rows if "reward_drl" in r]
    if scores:
        md += f"\nscore (DRL's mean measured reward over the cells): {np.mean(scores):+.3f}\n"
    print(md)
    if a.md:
        Path(a.md).write_text(md)
    if a.csv:
        pd.DataFrame(rows).to_csv(a.csv, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
