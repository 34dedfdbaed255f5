"""Benchmark: a DRL run against a PS2 run of `platoonctl run` on the same scenario.

    python tools/bench_policy.py [--pairs 5] [--scenarios default,paper_p40,flows_mixed]
                                 [--policy drl] [--dynamics sumo]

Whole process (the CLI as a subprocess, start to exit), no FCD, control every 0.1 s; the pairs
alternate PS2 / DRL after one warm-up pair, and the ratio is of the medians of CPU time (the
process and its preflight `sumo` child; primary, the machine is shared) and of wall time.
Target (issue 22): DRL <= 1.3x PS2.  Also printed: the DRL run's control rounds, how many of
them asked the policy, and how many of those were answered from the last call (the same
observations: exact).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TYPE_MAPS = {"flows_mixed": "@" + str(ROOT / "sumo_scenarios" / "flows_mixed" / "types.toml")}
TARGET = 1.3


def one(scenario: str, policy: str, dynamics: str) -> tuple[float, float, dict]:
    cfg = ROOT / "sumo_scenarios" / scenario / "scenario.sumocfg"
    with tempfile.TemporaryDirectory(prefix="bench-policy-") as tmp:
        out = Path(tmp) / "r"
        cmd = [sys.executable, "-m", "platoonctl", "run", str(cfg), "--policy", policy,
               "--dynamics", dynamics, "--fcd-period", "0", "--no-progress", "--no-plots",
               "--out", str(out)]
        if scenario in TYPE_MAPS:
            cmd += ["--type-map", TYPE_MAPS[scenario]]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        w0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=tmp)
        w1 = time.perf_counter()
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        s = json.loads((out / "summary.json").read_text())
    return r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, w1 - w0, s.get("control", {})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--scenarios", default="default,paper_p40,flows_mixed")
    ap.add_argument("--policy", default="drl")
    ap.add_argument("--dynamics", default="sumo")
    a = ap.parse_args(argv)
    rows = []
    for sc in a.scenarios.split(","):
        one(sc, "ps2", a.dynamics)  # warm-up pair (file caches)
        one(sc, a.policy, a.dynamics)
        cpu: dict[str, list[float]] = {"ps2": [], a.policy: []}
        wall: dict[str, list[float]] = {"ps2": [], a.policy: []}
        ctrl: dict = {}
        for _ in range(a.pairs):
            for pol in ("ps2", a.policy):
                c, w, info = one(sc, pol, a.dynamics)
                cpu[pol].append(c)
                wall[pol].append(w)
                if pol != "ps2":
                    ctrl = info
        med = {k: (statistics.median(cpu[k]), statistics.median(wall[k])) for k in cpu}
        r_cpu = med[a.policy][0] / med["ps2"][0]
        r_wall = med[a.policy][1] / med["ps2"][1]
        rows.append((sc, med, r_cpu, r_wall, ctrl))
        print(f"{sc}: ps2 {med['ps2'][0]:.2f} s CPU ({med['ps2'][1]:.2f} wall), {a.policy} "
              f"{med[a.policy][0]:.2f} s CPU ({med[a.policy][1]:.2f} wall): {r_cpu:.2f}x CPU, "
              f"{r_wall:.2f}x wall (target <= {TARGET}x) "
              f"{'ok' if r_cpu <= TARGET else 'MISSED'}; rounds {ctrl.get('rounds')}, "
              f"policy calls {ctrl.get('policy_calls')} (deciding as the last one "
              f"{ctrl.get('policy_calls_same_decisions')}), answered from the last call "
              f"{ctrl.get('policy_calls_reused')}", flush=True)
    return 0 if all(r[2] <= TARGET for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
