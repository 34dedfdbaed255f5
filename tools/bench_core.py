"""Benchmark of the batched pure core (issue 2): vehicle-decisions per second.

    PYTHONPATH=$PWD python tools/bench_core.py [--repeats 7] [--n-seq 64] [--n-veh 1000]

Single-threaded (OMP/MKL/OPENBLAS threads set to 1 before numpy is imported).  For each case
(PS2, actions all ones or random 0/1, l_max unbounded or 10, plus an all-CAV road, the worst
case of the l_max split) it times, as the median of --repeats interleaved runs on the same
sequences (wall clock; "(cpu)" is the core's rate in process CPU time, which other jobs on a
shared machine disturb less):

- core:  build_topology (platoon ids, Z, patterns, headways) + sequence_metrics (capacity,
         G_h, platoon statistics) -- the issue's "topology + patterns + capacity + G_h";
- obs:   build_observations of every vehicle (reported separately);
- ref:   the naive per-vehicle Python loop of tests/core/reference.py (topology + patterns +
         capacity + G_h) on --ref-seq sequences, scaled per vehicle.

A vehicle-decision is one vehicle of one sequence.  Target: >= 2 million per second.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.core import (  # noqa: E402
    MetricConfig,
    Penetration,
    TopologyConfig,
    build_observations,
    build_topology,
    sample_types,
    sequence_metrics,
)
from platoonctl.core.types import PATTERN_NAMES, TYPE_NAMES  # noqa: E402
from tests.core.reference import reference_capacity, reference_topology  # noqa: E402


def _timed(fn, *fn_args) -> tuple[float, float]:
    """(wall, cpu) seconds of one call; cpu time is less disturbed by other processes."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn(*fn_args)
    return time.perf_counter() - w0, time.process_time() - c0


def _core(types, actions, cfg, mcfg):
    """topology + patterns + capacity + G_h (+ platoon statistics)"""
    return sequence_metrics(build_topology(types, actions, cfg), mcfg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-seq", type=int, default=64, help="sequences per batch (E)")
    ap.add_argument("--n-veh", type=int, default=1000, help="vehicles per sequence (N)")
    ap.add_argument("--repeats", type=int, default=7, help="timed repeats (median), >= 5")
    ap.add_argument("--ref-seq", type=int, default=2, help="sequences for the Python reference")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.repeats < 5:
        ap.error("--repeats: need at least 5")

    rng = np.random.default_rng(args.seed)
    E, N = args.n_seq, args.n_veh
    types = sample_types(rng, E, N, Penetration())  # 25 % of each type
    random_actions = rng.integers(0, 2, size=(E, N), dtype=np.int8)
    mcfg = MetricConfig()
    terms = mcfg.terms()

    print(f"platoonctl core benchmark: E={E} x N={N} (PS2, 25 % each type), median of "
          f"{args.repeats}, threads=1, python {platform.python_version()}, numpy {np.__version__}, "
          f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f}")
    print(f"{'case':<26}{'topo ms':>9}{'metric ms':>10}{'core Mveh/s':>12}{'(cpu)':>10}"
          f"{'obs Mveh/s':>11}{'ref kveh/s':>11}{'speed-up':>9}")
    cases = [(a, lm) for a in ("ones", "random") for lm in (None, 10)]
    cases.append(("all-CAV", 10))  # worst case for the l_max split: one long chain per road
    for act_name, l_max in cases:
        actions = random_actions if act_name == "random" else None
        tt = np.zeros_like(types) if act_name == "all-CAV" else types
        cfg = TopologyConfig(scheme="ps2", l_max=l_max)
        topo = build_topology(tt, actions, cfg)
        names = [[TYPE_NAMES[t] for t in row] for row in tt[: args.ref_seq]]

        def ref(names=names, actions=actions, cfg=cfg):
            for r, row in enumerate(names):
                a = None if actions is None else actions[r].tolist()
                rt = reference_topology(row, a, scheme="ps2", l_max=cfg.l_max)
                reference_capacity(rt.pattern)
                pairs = [PATTERN_NAMES.index(p) for p in rt.pattern if p is not None]
                sum(terms[j] for j in pairs) / len(pairs)

        jobs = {
            "topo": (build_topology, tt, actions, cfg),
            "metric": (sequence_metrics, topo, mcfg),
            "core": (_core, tt, actions, cfg, mcfg),
            "obs": (build_observations, tt, topo.z, topo.headway_s),
            "ref": (ref,),
        }
        for fn, *fa in jobs.values():  # warm-up
            fn(*fa)
        wall: dict[str, list[float]] = {k: [] for k in jobs}
        cpu: dict[str, list[float]] = {k: [] for k in jobs}
        for _ in range(args.repeats):  # interleaved, so load changes hit all alike
            for name, (fn, *fa) in jobs.items():
                w, c = _timed(fn, *fa)
                wall[name].append(w)
                cpu[name].append(c)
        med = {k: statistics.median(v) for k, v in wall.items()}
        med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
        rate_core, rate_ref = E * N / med["core"], args.ref_seq * N / med["ref"]
        label = f"actions={act_name}, l_max={l_max or 'inf'}"
        print(f"{label:<26}{med['topo'] * 1e3:>9.2f}{med['metric'] * 1e3:>10.2f}"
              f"{rate_core / 1e6:>12.2f}{E * N / med_cpu['core'] / 1e6:>10.2f}"
              f"{E * N / med['obs'] / 1e6:>11.2f}{rate_ref / 1e3:>11.1f}"
              f"{rate_core / rate_ref:>8.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
