"""Benchmark: `platoonctl run` (in-process) against the bare `sumo` binary on the same scenario.

    python tools/bench_run.py [--reps 3] [--end S]

Cases (issue 3 and issue 10 targets):
  A  100 vehicles, 0.01 s step, 900 s, metrics every step        target <= 2.0x
  B  100 vehicles, 0.01 s step, 900 s, metrics every 0.1 s       target <= 1.3x
  C  1000 vehicles, 0.1 s step, 900 s, metrics every step        target <= 2.0x
  D  flows_mixed: 4 flows over 300 s (100 vehicles enter, then leave), 0.1 s step, 600 s,
     --type-map from its types.toml, metrics every step          target <= 2.0x

Both sides run without FCD (the bare binary writes none either); `platoonctl run` uses policy
PS2, sumo dynamics, control every 0.1 s, all its other outputs (parquet/CSV/summary/log).
Each repetition runs bare then ours, side by side; the ratio is of medians.  CPU time
(ours: process time plus the preflight `sumo` child; bare: rusage of the child) is the primary
figure because the machine is shared; wall time is reported too.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.sumo.runner import RunConfig, run  # noqa: E402

CASES = {
    "A": ("paper_p10", None, 2.0, "100 veh, 0.01 s step, metrics every step"),
    "B": ("paper_p10", 0.1, 1.3, "100 veh, 0.01 s step, metrics every 0.1 s"),
    "C": ("bench_1000", None, 2.0, "1000 veh, 0.1 s step, metrics every step"),
    "D": ("flows_mixed", None, 2.0, "flows over 300 s, 0.1 s step, metrics every step"),
}
#: scenario -> --type-map (scenarios with their own vType names)
TYPE_MAPS = {"flows_mixed": "@" + str(ROOT / "sumo_scenarios" / "flows_mixed" / "types.toml")}


def bare(cfg: Path, end: float | None) -> tuple[float, float]:
    cmd = ["sumo", "-c", str(cfg), "--no-step-log", "true", "--duration-log.disable", "true"]
    if end:
        cmd += ["--end", f"{end:g}"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    w1 = time.perf_counter()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime), w1 - w0


def ours(cfg: Path, sample: float | None, end: float | None) -> tuple[float, float]:
    tmap = TYPE_MAPS.get(cfg.parent.name, "")
    out = Path(tempfile.mkdtemp(prefix="bench-run-"))
    try:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the preflight `sumo` check
        c0, w0 = time.process_time(), time.perf_counter()
        run(RunConfig(scenario=cfg, policy="ps2", out=out, end_s=end, sample_interval_s=sample,
                      fcd_period_s=0, type_map=tmap), progress=False)
        c1, w1 = time.process_time(), time.perf_counter()
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        child = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
        return c1 - c0 + child, w1 - w0
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--end", type=float, default=None, help="simulated end [s] (default 900)")
    ap.add_argument("--cases", default="ABCD")
    ap.add_argument("--json", type=Path, default=None, help="also write results here")
    a = ap.parse_args(argv)
    # warm imports (pandas/pyarrow/libsumo) outside the timed region
    import pandas  # noqa: F401  (pyarrow imports it on first array conversion)
    import pyarrow.csv  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    import platoonctl.sumo.adapter  # noqa: F401  (imports libsumo)

    results = {}
    for case in a.cases:
        sc, sample, target, label = CASES[case]
        cfg = ROOT / "sumo_scenarios" / sc / "scenario.sumocfg"
        b_cpu, b_wall, o_cpu, o_wall = [], [], [], []
        for _ in range(a.reps):
            c, w = bare(cfg, a.end)
            b_cpu.append(c)
            b_wall.append(w)
            c, w = ours(cfg, sample, a.end)
            o_cpu.append(c)
            o_wall.append(w)
        med = statistics.median
        res = {
            "label": label, "target": target,
            "bare_cpu_s": b_cpu, "ours_cpu_s": o_cpu, "bare_wall_s": b_wall,
            "ours_wall_s": o_wall,
            "ratio_cpu": med(o_cpu) / med(b_cpu), "ratio_wall": med(o_wall) / med(b_wall),
        }
        results[case] = res
        print(f"{case} {label}: bare {med(b_cpu):.2f} s CPU ({med(b_wall):.2f} wall), "
              f"platoonctl run {med(o_cpu):.2f} s CPU ({med(o_wall):.2f} wall) -> "
              f"{res['ratio_cpu']:.2f}x CPU, {res['ratio_wall']:.2f}x wall "
              f"(target <= {target}x)", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
