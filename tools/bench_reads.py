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
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1500, help="timed steps per session")
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--only", nargs="*", default=None, help="candidates (default: all)")
    args = ap.parse_args(argv)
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
