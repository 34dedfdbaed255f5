"""Benchmark: what the fault machinery costs a fault-free run (target <= 2 % wall time).

Side by side in one process, interleaved, median of --repeats:

1. analytic topology: ``build_topology`` as it was before the fault hook (loaded from git,
   ``--base-rev``) vs today's with ``observable=None``, on an (E, N) batch;
2. analytic env: ``TopoVecEnv`` rounds with ``faults=None`` vs ``FaultConfig()`` (disabled);
3. SUMO: a short run of a scenario with no fault machinery (``faults=None``) vs the default
   ``FaultConfig()`` (monitor on: counters, no draws); plus, for information, a run with 10 %
   loss (the cost of real faults: draws and a second, fault-free topology per interval).

    PYTHONPATH=. python tools/bench_faults.py [--repeats 5] [--end 60] [--no-sumo]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
import types as pytypes
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _load_old_topology(rev: str):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:platoonctl/core/topology.py"],
                         capture_output=True, text=True, check=True).stdout
    if "observable" in src:
        raise SystemExit(f"--base-rev {rev}: its topology.py already has the fault hook")
    mod = pytypes.ModuleType("topology_before_faults")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, "topology_before_faults.py", "exec"), mod.__dict__)
    return mod.build_topology


def _interleaved(fns: dict, repeats: int, inner: int, stat=statistics.median) -> dict[str, float]:
    times: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(repeats):
        items = list(fns.items())
        for k, f in (items if r % 2 == 0 else items[::-1]):
            t0 = time.perf_counter()
            for _ in range(inner):
                f()
            times[k].append((time.perf_counter() - t0) / inner)
    return {k: stat(v) for k, v in times.items()}


def bench_analytic(repeats: int, rev: str) -> dict:
    from platoonctl.core.faults import FaultConfig
    from platoonctl.core.sampling import Penetration, sample_types
    from platoonctl.core.topology import TopologyConfig, build_topology
    from platoonctl.train.env import EnvConfig, TopoVecEnv

    old = _load_old_topology(rev)
    t = sample_types(np.random.default_rng(0), 64, 1000, Penetration(0.3, 0.3, 0.2, 0.2))
    act = (np.random.default_rng(1).random(t.shape) < 0.8).astype(np.int8)
    cfg = TopologyConfig()
    np.testing.assert_array_equal(old(t, act, cfg).z, build_topology(t, act, cfg).z)
    topo = _interleaved({"before": lambda: old(t, act, cfg),
                         "now_observable_none": lambda: build_topology(t, act, cfg)},
                        repeats, 20)

    def env_round(fc):
        env = TopoVecEnv(EnvConfig(n_episodes=64, n_vehicles=1000, rounds=4, faults=fc), seed=0)

        def go():
            env.reset(types=t)
            for _ in range(4):
                env.step(act)
        return go

    env = _interleaved({"faults_none": env_round(None), "faults_default": env_round(FaultConfig())},
                       repeats, 3)
    return {
        "topology_s": topo,
        "topology_ratio": topo["now_observable_none"] / topo["before"],
        "env_episode_s": env,
        "env_ratio": env["faults_default"] / env["faults_none"],
        "shape": list(t.shape),
    }


def bench_control_round(repeats: int) -> dict:
    """One SUMO control round on 100 vehicles: ``decide`` vs the disabled ``FaultMonitor``
    (the only code a fault-free run adds), interleaved; robust against machine load."""
    from platoonctl.core.faults import FaultConfig
    from platoonctl.core.sampling import Penetration, sample_types
    from platoonctl.core.topology import TopologyConfig, build_topology
    from platoonctl.policy.base import BUILTIN_POLICIES
    from platoonctl.sumo.controller import decide
    from platoonctl.sumo.faults import FaultMonitor

    t = sample_types(np.random.default_rng(0), 1, 100, Penetration(0.3, 0.3, 0.2, 0.2))[0]
    cfg = TopologyConfig()
    prev = build_topology(t, None, cfg)
    sp = np.full(100, 33.0)
    pol = BUILTIN_POLICIES["ps2"]
    mon = FaultMonitor(FaultConfig(), 0.1)
    fns = {"decide": lambda: decide(t, prev, pol, cfg, sp),
           "monitor": lambda: mon.round(t, prev, pol, cfg, sp)}
    # min over many short repeats: the least-disturbed estimate on a shared machine
    r = _interleaved(fns, max(repeats, 5) * 6, 300, stat=min)
    return {"round_s_min": r, "extra_per_round_s": r["monitor"] - r["decide"]}


def bench_sumo(repeats: int, end: float, scenario: Path) -> dict:
    from platoonctl.core.faults import FaultConfig
    from platoonctl.sumo.runner import RunConfig, run

    variants = {"no_machinery": None, "default_no_faults": FaultConfig(),
                "loss_10pct": FaultConfig(v2v_loss=0.1)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    summaries: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        def one(k: str, tag: str) -> None:
            cfg = RunConfig(scenario=scenario, policy="ps2", out=Path(tmp) / f"{k}_{tag}",
                            end_s=end, fcd_period_s=0, faults=variants[k], write_wide=False,
                            sample_interval_s=0.1)
            c0 = time.process_time()
            res = run(cfg, progress=False)
            cpu[k].append(time.process_time() - c0)
            times[k].append(res.wall_s)
            summaries[k] = res.summary

        one("no_machinery", "warmup")  # the first run in a process pays imports and caches
        times["no_machinery"].clear()
        cpu["no_machinery"].clear()
        # the comparison that matters, A B B A ...: each variant as often first as second
        for r in range(repeats):
            pair = ["no_machinery", "default_no_faults"]
            for k in (pair if r % 2 == 0 else pair[::-1]):
                one(k, str(r))
        for r in range(repeats):  # for information: the cost of real faults
            one("loss_10pct", str(r))
    med = {k: statistics.median(v) for k, v in times.items()}
    cmed = {k: statistics.median(v) for k, v in cpu.items()}
    rounds = summaries["default_no_faults"]["control"]["rounds"]
    same = ({k: v for k, v in summaries["no_machinery"].items() if k != "faults"}
            == {k: v for k, v in summaries["default_no_faults"].items() if k != "faults"})
    return {
        "scenario": str(scenario), "end_s": end, "wall_s_median": med,
        "wall_s_all": times, "cpu_s_median": cmed,
        "cpu_default_vs_none_ratio": cmed["default_no_faults"] / cmed["no_machinery"],
        "control_rounds": rounds,
        "default_vs_none_ratio": med["default_no_faults"] / med["no_machinery"],
        "loss10_vs_none_ratio": med["loss_10pct"] / med["no_machinery"],
        "fault_free_summaries_identical": same,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="repeats (median), >= 3")
    ap.add_argument("--end", type=float, default=60.0, help="simulated seconds per SUMO run")
    ap.add_argument("--scenario", type=Path, default=ROOT / "sumo_scenarios" / "paper_p30")
    ap.add_argument("--base-rev", default="8e951b0",
                    help="git revision of topology.py before the fault hook")
    ap.add_argument("--no-sumo", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    a = ap.parse_args()
    if a.repeats < 3:
        ap.error("--repeats: at least 3")
    out = {"analytic": bench_analytic(a.repeats, a.base_rev)}
    an = out["analytic"]
    print(f"analytic topology {an['shape']}: before {an['topology_s']['before'] * 1e3:.2f} ms, "
          f"now (observable=None) {an['topology_s']['now_observable_none'] * 1e3:.2f} ms, "
          f"ratio {an['topology_ratio']:.3f}")
    print(f"analytic env episode (4 rounds): faults=None {an['env_episode_s']['faults_none'] * 1e3:.1f}"
          f" ms, FaultConfig() {an['env_episode_s']['faults_default'] * 1e3:.1f} ms, "
          f"ratio {an['env_ratio']:.3f}")
    out["control_round"] = cr = bench_control_round(a.repeats)
    print(f"SUMO control round, 100 vehicles (min): decide {cr['round_s_min']['decide'] * 1e6:.1f}"
          f" us, with the disabled FaultMonitor {cr['round_s_min']['monitor'] * 1e6:.1f} us "
          f"(+{cr['extra_per_round_s'] * 1e6:.1f} us per round)")
    if not a.no_sumo:
        out["sumo"] = s = bench_sumo(a.repeats, a.end, a.scenario)
        extra = cr["extra_per_round_s"] * s["control_rounds"]
        s["monitor_share_of_run_from_round_bench"] = extra / s["wall_s_median"]["no_machinery"]
        m = s["wall_s_median"]
        print(f"SUMO {Path(s['scenario']).name}, {a.end:g} s simulated: no machinery "
              f"{m['no_machinery']:.2f} s, default FaultConfig() {m['default_no_faults']:.2f} s "
              f"(ratio {s['default_vs_none_ratio']:.3f}), 10 % loss {m['loss_10pct']:.2f} s "
              f"(ratio {s['loss10_vs_none_ratio']:.3f}); fault-free summaries identical: "
              f"{s['fault_free_summaries_identical']}")
        print(f"  CPU time ratio default/none {s['cpu_default_vs_none_ratio']:.3f}; monitor cost "
              f"from the round bench: {s['control_rounds']} rounds x "
              f"{cr['extra_per_round_s'] * 1e6:.1f} us = "
              f"{s['monitor_share_of_run_from_round_bench'] * 100:.2f} % of the run")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
