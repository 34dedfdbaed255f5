"""DRL vs PS1 / PS2 in a replicated disturbance grid, Holm-corrected over pre-declared metrics.

    python tools/grid_holm.py OUT [OUT ...]      # OUT = an `experiment disturbance --out` folder

Pre-declared metrics (lower is better for all): the paper's six peaks after the disturbance
(average and maximum TTCI, speed SD, average fuel, CO2, NOx) and the leader-excluded speed SD
integrated over the recovery window.  Per dynamics x penetration x reference, the paired
t-test p-values of the seven are Holm-adjusted; "worse" / "better" = adjusted p < 0.05 with
DRL above / below the reference.  Reads OUT/disturbance/peaks_<dyn>.csv; prints markdown.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.experiments.stats import holm  # noqa: E402

METRICS = (("peak", "ttci_mean"), ("peak", "ttci_max"), ("peak", "speed_sd"),
           ("peak", "fuel_mL_s_mean"), ("peak", "co2_mg_s_mean"), ("peak", "nox_mg_s_mean"),
           ("int_x", "speed_sd"))
ALPHA = 0.05


def rows(out: Path) -> list[dict]:
    res = []
    for f in sorted((out / "disturbance").glob("peaks_*.csv")):
        dyn = f.stem.removeprefix("peaks_")
        pk = pd.read_csv(f)
        for p in sorted(pk["p_cav"].unique()):
            sub = pk[pk["p_cav"] == p]
            for ref in ("ps1", "ps2"):
                sel = [sub[(sub["family"] == fam) & (sub["column"] == col)].iloc[0]
                       for fam, col in METRICS
                       if not sub[(sub["family"] == fam) & (sub["column"] == col)].empty]
                ps = [float(r[f"drl_vs_{ref}.p"]) for r in sel]
                adj = holm(ps)
                for r, a in zip(sel, adj, strict=True):
                    pct = float(r[f"drl_vs_{ref}.pct"])
                    verdict = ("worse" if a < ALPHA and pct > 0 else "better" if a < ALPHA
                               and pct < 0 else "n.s.")
                    res.append({"out": out.name, "dynamics": dyn, "p_cav": p, "ref": ref,
                                "metric": f"{r['family']} {r['column']}", "pct": pct,
                                "lo": float(r[f"drl_vs_{ref}.lo"]),
                                "hi": float(r[f"drl_vs_{ref}.hi"]),
                                "p": float(r[f"drl_vs_{ref}.p"]), "p_holm": float(a),
                                "verdict": verdict})
    return res


def main(argv: list[str]) -> int:
    allr = [r for d in argv for r in rows(Path(d))]
    print("| grid | dynamics | P_CAV | vs | worse (Holm) | better (Holm) | leader-excl. int. "
          "speed SD: % [95 % CI], p, p_Holm |")
    print("|---|---|---|---|---|---|---|")
    keys = sorted({(r["out"], r["dynamics"], r["p_cav"], r["ref"]) for r in allr})
    for k in keys:
        g = [r for r in allr if (r["out"], r["dynamics"], r["p_cav"], r["ref"]) == k]
        worse = ", ".join(r["metric"] for r in g if r["verdict"] == "worse") or "none"
        better = ", ".join(r["metric"] for r in g if r["verdict"] == "better") or "none"
        sd = [r for r in g if r["metric"] == "int_x speed_sd"]
        sdt = (f"{sd[0]['pct']:+.1f} % [{sd[0]['lo']:+.1f}, {sd[0]['hi']:+.1f}], "
               f"{sd[0]['p']:.3g}, {sd[0]['p_holm']:.3g}" if sd else "–")
        print(f"| {k[0]} | {k[1]} | {k[2]:g} | {k[3].upper()} | {worse} | {better} | {sdt} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
