"""Benchmark of ``platoonctl experiment generalization`` (target: 10 000 trials x 4 policies in
<= 2 min on 2 cores).  Runs the sweep without the cache (fresh OUT each repeat) and prints wall
time, CPU time per policy (load independent) and the load average, median of the repeats.

    PYTHONPATH=$PWD python tools/bench_generalization.py --trials 10000 --repeats 1 [--policy F]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

from platoonctl.experiments import generalization as G
from platoonctl.experiments.common import find_policy
from platoonctl.experiments.executor import ExecOptions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--chunk", type=int, default=250)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--policy", default=None)
    a = ap.parse_args()
    pfile = find_policy(a.policy)
    kept, notes = G.resolve_policies(("drl", "ps2", "ps1", "oracle"), str(pfile) if pfile else None)
    for n in notes:
        print("note:", n)
    cfg = G.GeneralizationConfig(trials=a.trials, chunk=a.chunk, policies=kept,
                                 policy_file=str(pfile) if "drl" in kept else None)
    walls, cpus = [], []
    for r in range(a.repeats):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            s = G.run(cfg, d, ExecOptions(workers=a.workers, progress=False))
            walls.append(time.perf_counter() - t0)
            cpus.append(s["cpu_s_by_policy"])
            print(f"repeat {r}: wall {walls[-1]:.1f} s, load {os.getloadavg()[0]:.1f}, cpu "
                  + ", ".join(f"{k} {v:.1f}" for k, v in s["cpu_s_by_policy"].items()))
    tot = [sum(c.values()) for c in cpus]
    print(f"{a.trials} trials x {len(kept)} policies ({', '.join(kept)}): median wall "
          f"{statistics.median(walls):.1f} s, median CPU {statistics.median(tot):.1f} s "
          f"(= {statistics.median(tot) / (a.workers or os.cpu_count() or 1):.1f} s on "
          f"{a.workers or os.cpu_count()} unloaded cores)")


if __name__ == "__main__":
    main()
