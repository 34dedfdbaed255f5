"""Run every shipped paper scenario x {ps1, ps2, none} x {sumo, paper} once and tabulate
collisions, emergency brakings, recovery time and the paper's peak metrics.

    python tools/run_matrix.py [--out runs/matrix] [--end 900] [--sample-interval 0.1]

Runs in-process one after the other (libsumo is one simulation per process; close + start
between runs).  Writes <out>/matrix.csv and <out>/matrix.md next to the run directories.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.sumo.runner import RunConfig, run  # noqa: E402

FIELDS = ("scenario", "policy", "dynamics", "complete", "collisions", "emergency_brakings",
          "eb_max_decel", "recovery_s", "peak_ttci_mean", "peak_speed_sd", "peak_fuel_mL_s",
          "peak_co2_mg_s", "peak_nox_mg_s", "fuel_L_100km", "max_platoon", "min_gap_m", "wall_s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "matrix")
    ap.add_argument("--end", type=float, default=None, help="simulated end [s] (default 900)")
    ap.add_argument("--sample-interval", type=float, default=0.1, help="[s]")
    ap.add_argument("--fcd-period", type=float, default=0.0, help="[s], 0 = no FCD")
    ap.add_argument("--scenarios", nargs="*", default=["paper_p10", "paper_p20", "paper_p30",
                                                        "paper_p40"])
    ap.add_argument("--policies", nargs="*", default=["ps1", "ps2", "none"])
    ap.add_argument("--dynamics", nargs="*", default=["sumo", "paper"])
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for sc in a.scenarios:
        for dyn in a.dynamics:
            for pol in a.policies:
                name = f"{sc}_{pol}_{dyn}"
                cfg = RunConfig(scenario=ROOT / "sumo_scenarios" / sc, policy=pol, dynamics=dyn,
                                out=a.out / name, end_s=a.end,
                                sample_interval_s=a.sample_interval,
                                fcd_period_s=a.fcd_period)
                t0 = time.perf_counter()
                res = run(cfg, progress=False)
                s = res.summary
                pk = s["peaks_after_disturbance"]
                row = {
                    "scenario": sc, "policy": pol, "dynamics": dyn, "complete": s["complete"],
                    "collisions": s["collisions"]["count"],
                    "emergency_brakings": s["emergency_brakings"]["count"],
                    "eb_max_decel": s["emergency_brakings"]["max_decel_mps2"],
                    "recovery_s": s["recovery"]["time_s"],
                    "peak_ttci_mean": pk["ttci_mean"], "peak_speed_sd": pk["speed_sd"],
                    "peak_fuel_mL_s": pk["fuel_mL_s_mean"], "peak_co2_mg_s": pk["co2_mg_s_mean"],
                    "peak_nox_mg_s": pk["nox_mg_s_mean"],
                    "fuel_L_100km": s["energy"]["fuel_L_per_100km"],
                    "max_platoon": s["platoons"]["max_size"], "min_gap_m": s["min_gap_m"],
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
                rows.append(row)
                print(" ".join(f"{k}={row[k]}" for k in FIELDS), flush=True)
                with (a.out / "matrix.csv").open("w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=FIELDS)
                    w.writeheader()
                    w.writerows(rows)

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    md = ["| " + " | ".join(FIELDS) + " |", "|" + "---|" * len(FIELDS)]
    md += ["| " + " | ".join(fmt(r[k]) for k in FIELDS) + " |" for r in rows]
    (a.out / "matrix.md").write_text("\n".join(md) + "\n")
    print(f"wrote {a.out / 'matrix.csv'} and matrix.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
