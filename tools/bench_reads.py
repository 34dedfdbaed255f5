"""Micro-benchmark: ways of reading the run loop's per-step state from libsumo (issue 19).

    python tools/bench_reads.py [--rounds 5] [--steps 1500] [--warmup 50]

For each (scenario, step length) every candidate runs in its own libsumo session (start,
warm-up, N timed steps, close); one round runs every candidate once, the order rotating per
round, so candidates alternate under the same machine load.  Per step it times the SUMO step
and the read separately (perf_counter_ns) and reports the medians over rounds of the
per-step means, in microseconds; "step+read" is what a candidate costs the loop (a
subscription also makes SUMO's step assemble its results).

Candidates (what the loop needs: speeds every step; positions, accelerations on full reads):
  step           the step alone (baseline)
  get_v          per-vehicle raw SWIG getter of the speed, np.fromiter(map(...))  (today)
  get_v_list     the same getter into np.array(list(map(...)))
  get_pva        lane position, speed, acceleration getters (today's full read)
  sub_v          variable subscription [speed] per vehicle, getAllSubscriptionResults
  sub_pva        variable subscription [lane position, speed, acceleration]
  ctx_v          edge context subscription, vehicle domain, [speed]
  ctx_pva        edge context subscription, vehicle domain, [lane position, speed, accel]
  idlist         vehicle.getIDList() every step (instead of keeping the fleet's id list)

Each session checks that its values equal the getters' bit for bit (the floats the run
records must not change).

    python tools/bench_reads.py --loop [--trees /tmp/pre19 .] [--rounds 5]

``--loop``: the run loop's own per-step Python instead: StateReader.read + Recorder.sample
(its chunk flush left out: the metrics are not per step) after each real libsumo step, with
the platoonctl of each tree in turn (a subprocess each, alternating), medians of the
per-step means [us].
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.environ.get("BENCH_READS_TREE", str(ROOT)))

from platoonctl.sumo import adapter as _adapter  # noqa: E402  (the one libsumo importer)

ls = _adapter.libsumo
raw = ls._libsumo
tc = ls.constants

SP, LP, AC = tc.VAR_SPEED, tc.VAR_LANEPOSITION, tc.VAR_ACCELERATION
CANDIDATES = ("step", "get_v", "get_v_list", "get_pva", "sub_v", "sub_pva", "ctx_v",
              "ctx_pva", "idlist")
CASES = (("paper_p10", 0.01), ("paper_p10", 0.1), ("bench_1000", 0.1), ("bench_1000", 0.01))


def _start(cfg: Path, step: float) -> None:
    ls.start(["sumo", "-c", str(cfg), "--step-length", f"{step:g}", "--end", "100000",
              "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable",
              "true", "--time-to-teleport", "-1"])


def _reader(name: str, ids: list[str], edges: list[str]):
    """(setup after warm-up, read per step) of a candidate."""
    gv, gp, ga = raw.vehicle_getSpeed, raw.vehicle_getLanePosition, raw.vehicle_getAcceleration
    n = len(ids)
    f64 = np.float64

    if name == "step":
        return lambda: None
    if name == "get_v":
        return lambda: np.fromiter(map(gv, ids), f64, n)
    if name == "get_v_list":
        return lambda: np.array(list(map(gv, ids)), f64)
    if name == "get_pva":
        return lambda: (np.fromiter(map(gp, ids), f64, n), np.fromiter(map(gv, ids), f64, n),
                        np.fromiter(map(ga, ids), f64, n))
    if name == "idlist":
        return raw.vehicle_getIDList
    pva = name.endswith("pva")
    var = [LP, SP, AC] if pva else [SP]
    if name.startswith("sub"):
        for v in ids:
            ls.vehicle.subscribe(v, var)
        get_all = raw.vehicle_getAllSubscriptionResults
    else:
        for e in edges:
            ls.edge.subscribeContext(e, tc.CMD_GET_VEHICLE_VARIABLE, 1.0, var)  # 0 misses some
        ctx = raw.edge_getContextSubscriptionResults
        if len(edges) == 1:
            e0 = edges[0]

            def get_all():
                return ctx(e0)
        else:
            def get_all():
                r = {}
                for e in edges:
                    r.update(ctx(e))
                return r
    if not pva:
        return lambda: (lambda r: np.fromiter((r[v][SP] for v in ids), f64, n))(get_all())

    def read_pva():
        r = get_all()
        rows = [r[v] for v in ids]
        return (np.fromiter((d[LP] for d in rows), f64, n),
                np.fromiter((d[SP] for d in rows), f64, n),
                np.fromiter((d[AC] for d in rows), f64, n))
    return read_pva


def _check(name: str, got, ids: list[str]) -> None:
    """The candidate's floats equal the getters' (bit for bit)."""
    if name in ("step", "idlist"):
        return
    want_v = np.fromiter(map(raw.vehicle_getSpeed, ids), np.float64, len(ids))
    v = got[1] if isinstance(got, tuple) else got
    if not np.array_equal(v.view(np.int64), want_v.view(np.int64)):
        raise SystemExit(f"{name}: speeds differ from the getters'")
    if isinstance(got, tuple):
        want_p = np.fromiter(map(raw.vehicle_getLanePosition, ids), np.float64, len(ids))
        want_a = np.fromiter(map(raw.vehicle_getAcceleration, ids), np.float64, len(ids))
        if not (np.array_equal(got[0], want_p) and np.array_equal(got[2], want_a)):
            raise SystemExit(f"{name}: positions/accelerations differ from the getters'")


def session(cfg: Path, step: float, name: str, warmup: int, steps: int) -> tuple[float, float]:
    """Mean per-step (step, read) cost [us] of one candidate in a fresh libsumo session."""
    _start(cfg, step)
    try:
        for _ in range(warmup):
            ls.simulationStep()
        ids = list(raw.vehicle_getIDList())
        edges = list(dict.fromkeys(raw.vehicle_getRoadID(v) for v in ids))
        read = _reader(name, ids, edges)
        do_step = raw.simulation_step
        clock = time.perf_counter_ns
        do_step(0.0)  # the subscriptions' first results
        t_step = t_read = 0
        got = None
        for _ in range(steps):
            t0 = clock()
            do_step(0.0)
            t1 = clock()
            got = read()
            t2 = clock()
            t_step += t1 - t0
            t_read += t2 - t1
        _check(name, got, ids)
        return t_step / steps / 1e3, t_read / steps / 1e3
    finally:
        ls.close()


def loop_worker(scen: str, dt: float, warmup: int, steps: int) -> dict[str, float]:
    """Mean per-step cost [us] of the loop's read + sample (this process' platoonctl)."""
    from platoonctl.sumo.adapter import SumoAdapter
    from platoonctl.sumo.recorder import Recorder
    from platoonctl.sumo.runner import StateReader

    step_ms = round(dt * 1000)
    cfg = ROOT / "sumo_scenarios" / scen / "scenario.sumocfg"
    with tempfile.TemporaryDirectory() as tmp, SumoAdapter() as ad:
        ad.start(["-c", str(cfg), "--step-length", f"{dt:g}", "--end", "100000",
                  "--no-step-log", "true", "--no-warnings", "true"], Path(tmp) / "err")
        departed, arrived, teleported, get_speed = ad.hot_path()
        reads = StateReader(ad, get_speed, step_ms, euler=True)
        rec = Recorder(Path(tmp), 20.0, 5.0, 10**6, write_wide=False)
        rec.flush = lambda: setattr(rec, "_n", 0)  # the chunk metrics are not per step
        step = ad.raw_step
        step()  # the shipped scenarios insert their vehicles in the first step
        ids = list(ad.vehicle_ids())
        clock = time.perf_counter_ns
        t_step = t_read = t_sample = 0
        for k in range(2, warmup + steps + 2):
            if k == warmup + 2:
                t_step = t_read = t_sample = 0
            t0 = clock()
            step()
            t1 = clock()
            t_ms = k * step_ms
            state = reads.read(t_ms, ids, True)
            ids = state.ids
            t2 = clock()
            rec.sample(t_ms / 1000, ids, state.pos, state.speed, state.accel, None)
            t3 = clock()
            t_step, t_read, t_sample = t_step + t1 - t0, t_read + t2 - t1, t_sample + t3 - t2
    return {"step": t_step / steps / 1e3, "read": t_read / steps / 1e3,
            "sample": t_sample / steps / 1e3}


def loop_main(args: argparse.Namespace) -> int:
    trees = [str(Path(t).resolve()) for t in args.trees]
    for scen, dt in CASES:
        res: dict[str, list[dict[str, float]]] = {t: [] for t in trees}
        for r in range(args.rounds):
            for tree in trees[r % 2:] + trees[: r % 2]:
                env = {**os.environ, "BENCH_READS_TREE": tree, "PYTHONPATH": tree}
                out = subprocess.run([sys.executable, __file__, "--loop-worker", scen, str(dt),
                                      str(args.warmup), str(args.steps)], env=env,
                                     capture_output=True, text=True, check=True).stdout
                res[tree].append(json.loads(out.splitlines()[-1]))
        print(f"\n{scen}, step {dt:g} s, loop read+sample ({args.rounds} rounds x "
              f"{args.steps} steps, alternating, medians of per-step means, us)")
        print(f"  {'tree':<28}{'step':>9}{'read':>9}{'sample':>9}{'read+sample':>13}")
        for tree in trees:
            m = {k: statistics.median(x[k] for x in res[tree]) for k in ("step", "read", "sample")}
            both = statistics.median(x["read"] + x["sample"] for x in res[tree])
            print(f"  {tree[-28:]:<28}{m['step']:>9.1f}{m['read']:>9.1f}{m['sample']:>9.1f}"
                  f"{both:>13.1f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--loop-worker"]:
        scen, dt, warmup, steps = argv[1], float(argv[2]), int(argv[3]), int(argv[4])
        print(json.dumps(loop_worker(scen, dt, warmup, steps)))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1500, help="timed steps per session")
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--only", nargs="*", default=None, help="candidates (default: all)")
    ap.add_argument("--loop", action="store_true", help="the loop's read + sample per step")
    ap.add_argument("--trees", nargs="+", default=[str(ROOT)],
                    help="--loop: platoonctl source trees to compare (alternating)")
    args = ap.parse_args(argv)
    if args.loop:
        return loop_main(args)
    names = args.only or list(CANDIDATES)
    for scen, dt in CASES:
        cfg = ROOT / "sumo_scenarios" / scen / "scenario.sumocfg"
        res: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
        for r in range(args.rounds):
            order = names[r % len(names):] + names[: r % len(names)]
            for name in order:
                res[name].append(session(cfg, dt, name, args.warmup, args.steps))
        print(f"\n{scen}, step {dt:g} s ({args.rounds} rounds x {args.steps} steps, medians "
              "of per-step means, us)")
        print(f"  {'candidate':<12}{'step':>9}{'read':>9}{'step+read':>11}{'vs step':>9}")
        base = statistics.median(s + rd for s, rd in res.get("step", [(np.nan, 0.0)]))
        for name in names:
            s = statistics.median(x[0] for x in res[name])
            rd = statistics.median(x[1] for x in res[name])
            tot = statistics.median(x[0] + x[1] for x in res[name])
            print(f"  {name:<12}{s:>9.1f}{rd:>9.1f}{tot:>11.1f}{tot - base:>+9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
