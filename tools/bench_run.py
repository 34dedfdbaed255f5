"""Benchmark: `platoonctl run` against the bare `sumo` binary on the same scenario files.

    python tools/bench_run.py [--pairs 5] [--end S] [--cases ABCDEF] [--checkout DIR ...]
                              [--json FILE] [--in-process]

Cases and their targets: below (written from CASES, the one source of the targets; the
README quotes them from there, tests/sumo/test_bench_run.py checks it).

Whole-process mode (the default): each side is a subprocess timed from spawn to exit:
  bare:  sumo -c CFG --no-step-log true --duration-log.disable true [--end S]
  ours:  python -m platoonctl run CFG --policy ps2 --fcd-period 0 --no-progress [--no-plots]
         --out TMP
         [--sample-interval ..] [--type-map ..] [--end S]
         (PYTHONPATH=the checkout, cwd a temp dir; the scenario files are always this
         checkout's sumo_scenarios/, so every side runs the same files)
After one warm-up round (not counted), each of --pairs rounds runs bare, then each --checkout
in turn.  Per process: CPU = user + sys of the child from os.wait4, which includes its waited-for
children (ours: the preflight `sumo` check, which platoonctl caches per input bytes, so it
runs in the warm-up round only unless --no-check-cache); wall = perf_counter around spawn..wait4; peak RSS =
ru_maxrss of the same wait4 (a max over the process and its children); start-up = the run's
startup.json (the run writes it when PLATOONCTL_T0, the time.time() just before the spawn, is
set; a checkout without it reports none).  Medians per side; ratios are of medians.  A no-op
start-up (`python -c pass`, `python -m platoonctl --version`, `... run --help`, wall) is
measured the same way, alternating, before the cases.

The machine is usually shared: CPU time is the primary figure, wall time is reported too, and
the load average at the start and the end is recorded.  `--json FILE` keeps every raw figure.

`--in-process` is the older mode: `platoonctl.sumo.runner.run` called in this process (imports
warmed outside the timed region; no start-up, no RSS) against the bare binary.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "sumo_scenarios"

#: case -> (scenario, sample interval, policy, ratio target, label)
CASES: dict[str, tuple[str, float | None, str, float | None, str]] = {
    "A": ("paper_p10", None, "ps2", 1.6, "100 veh, 0.01 s step, metrics every step"),
    "B": ("paper_p10", 0.1, "ps2", 1.2, "100 veh, 0.01 s step, metrics every 0.1 s"),
    "C": ("bench_1000", None, "ps2", 1.6, "1000 veh, 0.1 s step, metrics every step"),
    "D": ("flows_mixed", None, "ps2", 2.0, "flows over 300 s, 0.1 s step, metrics every step"),
    "E": ("flows_mixed", None, "drl", None, "as D, the shipped DRL policy"),
    "F": ("highway_3lane", None, "ps2", 2.5, "3 lanes + on-ramp, 300 veh, 0.1 s step"),
    "T": ("tiny", None, "ps2", None, "tiny (tool check)"),
}
#: scenario -> --type-map (scenarios with their own vType names)
TYPE_MAPS = {"flows_mixed": "@" + str(SCENARIOS / "flows_mixed" / "types.toml")}
#: case -> its long description (--help)
DESCRIPTIONS = {
    "A": "paper_p10: 100 vehicles, 0.01 s step, 900 s, metrics every step",
    "B": "paper_p10, metrics every 0.1 s (--sample-interval 0.1)",
    "C": "bench_1000: 1000 vehicles, 0.1 s step, 900 s, metrics every step",
    "D": "flows_mixed: 4 flows over 300 s (100 vehicles enter, then leave), 0.1 s step, "
         "600 s, --type-map from its types.toml, metrics every step",
    "E": "as D with the shipped DRL policy (--policy drl)",
    "F": "highway_3lane: 3 lanes and an on-ramp, 300 vehicles, 0.1 s step, 480 s, "
         "metrics every step (issue 30)",
    "T": "tiny (not in the default set: a quick check of the tool itself)",
}
STARTUP_TARGET_S = 0.3
RSS_MARGIN_MB = 100.0
#: policies the RSS target applies to
RSS_POLICIES = {"ps1", "ps2", "none"}


# -- whole process
def _spawn(cmd: list[str], *, env: dict[str, str] | None = None, cwd: Path | None = None,
           t0_env: bool = False) -> dict:
    """Run ``cmd`` to its exit; its own rusage (os.wait4) and wall time.  ``t0_env``: pass
    PLATOONCTL_T0 = time.time() just before the spawn."""
    env = dict(os.environ if env is None else env)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        w0 = time.perf_counter()
        if t0_env:
            env["PLATOONCTL_T0"] = repr(time.time())
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=cwd,
                                stdin=subprocess.DEVNULL)
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - w0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            tail = err.read().decode(errors="replace").strip().splitlines()[-5:]
            raise SystemExit(f"bench_run: {' '.join(cmd)} exited {proc.returncode}:\n  "
                             + "\n  ".join(tail))
    return {"cpu_s": ru.ru_utime + ru.ru_stime, "user_s": ru.ru_utime, "sys_s": ru.ru_stime,
            "wall_s": wall, "maxrss_mb": ru.ru_maxrss / 1024}  # Linux: ru_maxrss in KiB


def _bare_cmd(cfg: Path, end: float | None) -> list[str]:
    cmd = ["sumo", "-c", str(cfg), "--no-step-log", "true", "--duration-log.disable", "true"]
    if end:
        cmd += ["--end", f"{end:g}"]
    return cmd


def no_plots(checkout: Path) -> list[str]:
    """``--no-plots`` where the checkout's ``run`` has it (its pictures are not the run's cost
    against bare sumo; older checkouts draw none)."""
    run_py = checkout / "platoonctl" / "commands" / "run.py"
    return ["--no-plots"] if run_py.is_file() and "--no-plots" in run_py.read_text() else []


def _ours_cmd(cfg: Path, sample: float | None, policy: str, end: float | None,
              out: Path, checkout: Path = ROOT) -> list[str]:
    cmd = [sys.executable, "-m", "platoonctl", "run", str(cfg), "--policy", policy,
           "--fcd-period", "0", "--no-progress", *no_plots(checkout), "--out", str(out)]
    if sample is not None:
        cmd += ["--sample-interval", f"{sample:g}"]
    if cfg.parent.name in TYPE_MAPS:
        cmd += ["--type-map", TYPE_MAPS[cfg.parent.name]]
    if end:
        cmd += ["--end", f"{end:g}"]
    return cmd


#: set by --no-check-cache: every run repeats its preflight `sumo` check
NO_CHECK_CACHE = {"PLATOONCTL_NO_CHECK_CACHE": "1"}


def _checkout_env(checkout: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(checkout)
    env.pop("PLATOONCTL_T0", None)
    env.update(extra or {})
    return env


def bare_wp(cfg: Path, end: float | None, work: Path) -> dict:
    return _spawn(_bare_cmd(cfg, end), cwd=work)


def ours_wp(checkout: Path, cfg: Path, sample: float | None, policy: str, end: float | None,
            work: Path, extra_env: dict[str, str] | None = None) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-run-", dir=work)) / "run"
    try:
        r = _spawn(_ours_cmd(cfg, sample, policy, end, out, checkout),
                   env=_checkout_env(checkout, extra_env),
                   cwd=work, t0_env=True)
        st = out / "startup.json"
        r["startup_s"] = json.loads(st.read_text())["startup_s"] if st.exists() else None
        return r
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)


def _medians(runs: list[dict]) -> dict:
    med: dict[str, float | None] = {}
    for key in ("cpu_s", "wall_s", "maxrss_mb", "startup_s"):
        vals = [r[key] for r in runs if r.get(key) is not None]
        med[key] = statistics.median(vals) if vals else None
    return med


def noop_startup(checkouts: dict[str, Path], pairs: int, work: Path) -> dict:
    """Wall/CPU/RSS of commands that simulate nothing, per checkout, alternating."""
    cmds = {"python -c pass": ([sys.executable, "-c", "pass"], None),
            **{f"{lab}: --version": ([sys.executable, "-m", "platoonctl", "--version"], co)
               for lab, co in checkouts.items()},
            **{f"{lab}: run --help": ([sys.executable, "-m", "platoonctl", "run", "--help"], co)
               for lab, co in checkouts.items()}}
    runs: dict[str, list[dict]] = {k: [] for k in cmds}
    for i in range(pairs + 1):  # round 0: warm-up
        for name, (cmd, co) in cmds.items():
            r = _spawn(cmd, env=_checkout_env(co) if co else None, cwd=work)
            if i:
                runs[name].append(r)
    return {name: {"runs": rs, "median": _medians(rs)} for name, rs in runs.items()}


def whole_process(a: argparse.Namespace) -> dict:
    checkouts = _checkouts(a.checkout)
    work = Path(tempfile.mkdtemp(prefix="bench-run-work-"))
    meta = {"mode": "whole-process", "pairs": a.pairs, "end_s": a.end, "cases": a.cases,
            "checkouts": {k: str(v) for k, v in checkouts.items()}, "python": sys.executable,
            "sumo": shutil.which("sumo"), "nproc": os.cpu_count(),
            "check_cache": not a.no_check_cache, "loadavg_start": os.getloadavg()}
    extra = NO_CHECK_CACHE if a.no_check_cache else None
    results: dict = {"meta": meta, "noop": {}, "cases": {}}
    try:
        if not a.no_noop:
            results["noop"] = noop_startup(checkouts, a.pairs, work)
            _print_noop(results["noop"])
        _print_header(checkouts)
        for case in a.cases:
            sc, sample, policy, target, label = CASES[case]
            cfg = SCENARIOS / sc / "scenario.sumocfg"
            bare_runs: list[dict] = []
            our_runs: dict[str, list[dict]] = {k: [] for k in checkouts}
            for i in range(a.pairs + 1):  # round 0: warm-up
                b = bare_wp(cfg, a.end, work)
                o = {k: ours_wp(co, cfg, sample, policy, a.end, work, extra)
                     for k, co in checkouts.items()}
                if i:
                    bare_runs.append(b)
                    for k, r in o.items():
                        our_runs[k].append(r)
            res = _case_result(case, label, policy, target, bare_runs, our_runs)
            results["cases"][case] = res
            _print_case(case, res)
            if a.json:  # keep what is done if a later case fails
                _write_json(a.json, results)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        meta["loadavg_end"] = os.getloadavg()
    print(f"load average: start {_load(meta['loadavg_start'])}, end {_load(meta['loadavg_end'])}"
          f" ({os.cpu_count()} CPUs); medians of {a.pairs} pairs after a warm-up", flush=True)
    return results


def _case_result(case: str, label: str, policy: str, target: float | None,
                 bare_runs: list[dict], our_runs: dict[str, list[dict]]) -> dict:
    bm = _medians(bare_runs)
    res: dict = {"label": label, "policy": policy, "target": target,
                 "bare": {"runs": bare_runs, "median": bm}, "ours": {}}
    for k, runs in our_runs.items():
        om = _medians(runs)
        r_cpu, r_wall = om["cpu_s"] / bm["cpu_s"], om["wall_s"] / bm["wall_s"]
        rss_ok = (om["maxrss_mb"] <= bm["maxrss_mb"] + RSS_MARGIN_MB
                  if policy in RSS_POLICIES else None)
        st_ok = om["startup_s"] <= STARTUP_TARGET_S if om["startup_s"] is not None else None
        res["ours"][k] = {
            "runs": runs, "median": om, "ratio_cpu": r_cpu, "ratio_wall": r_wall,
            "met_ratio_cpu": r_cpu <= target if target else None,
            "met_ratio_wall": r_wall <= target if target else None,
            "met_rss": rss_ok, "met_startup": st_ok}
    return res


def _checkouts(dirs: list[Path] | None) -> dict[str, Path]:
    dirs = [d.resolve() for d in (dirs or [ROOT])]
    out: dict[str, Path] = {}
    for i, d in enumerate(dirs):
        if not (d / "platoonctl" / "__init__.py").is_file():
            raise SystemExit(f"bench_run: --checkout {d}: no platoonctl/ package there")
        lab = d.name if [x.name for x in dirs].count(d.name) == 1 else f"{i}:{d.name}"
        out[lab] = d
    return out


# -- output
def _load(la: tuple[float, float, float]) -> str:
    return "/".join(f"{x:.2f}" for x in la)


def _f(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def _yn(x: bool | None) -> str:
    return "-" if x is None else ("yes" if x else "NO")


def _print_noop(noop: dict) -> None:
    print("no-op start-up (medians):", flush=True)
    for name, d in noop.items():
        m = d["median"]
        print(f"  {name:<40} wall {_f(m['wall_s'], '{:.3f}')} s  CPU {_f(m['cpu_s'], '{:.3f}')} s"
              f"  RSS {_f(m['maxrss_mb'], '{:.0f}')} MB", flush=True)


_ROW = "{:<4} {:<14} {:>8} {:>8} {:>7} {:>8} {:>6} {:>6} {:>6}  {}"


def _print_header(checkouts: dict[str, Path]) -> None:
    print(_ROW.format("case", "side", "CPU s", "wall s", "RSS MB", "start s", "CPU x", "wall x",
                      "target", "met cpu/wall/rss/start"), flush=True)


def _print_case(case: str, res: dict) -> None:
    bm = res["bare"]["median"]
    print(_ROW.format(case, "bare sumo", _f(bm["cpu_s"]), _f(bm["wall_s"]),
                      _f(bm["maxrss_mb"], "{:.0f}"), "", "", "", "", ""), flush=True)
    tgt = _f(res["target"], "{:.1f}x") if res["target"] else "-"
    for k, o in res["ours"].items():
        m = o["median"]
        met = "/".join(_yn(o[x]) for x in ("met_ratio_cpu", "met_ratio_wall", "met_rss",
                                           "met_startup"))
        print(_ROW.format("", k[:14], _f(m["cpu_s"]), _f(m["wall_s"]),
                          _f(m["maxrss_mb"], "{:.0f}"), _f(m["startup_s"], "{:.3f}"),
                          _f(o["ratio_cpu"]), _f(o["ratio_wall"]), tgt, met), flush=True)
    print(f"     ({res['label']}; policy {res['policy']})", flush=True)


def _write_json(path: Path, results: dict) -> None:
    path.write_text(json.dumps(results, indent=2) + "\n")


# -- in process (the older mode)
def bare(cfg: Path, end: float | None) -> tuple[float, float]:
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    subprocess.run(_bare_cmd(cfg, end), check=True, capture_output=True)
    w1 = time.perf_counter()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime), w1 - w0


def ours(cfg: Path, sample: float | None, end: float | None,
         policy: str = "ps2") -> tuple[float, float]:
    from platoonctl.sumo.runner import RunConfig, run

    tmap = TYPE_MAPS.get(cfg.parent.name, "")
    out = Path(tempfile.mkdtemp(prefix="bench-run-"))
    try:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the preflight `sumo` check
        c0, w0 = time.process_time(), time.perf_counter()
        run(RunConfig(scenario=cfg, policy=policy, out=out, end_s=end,
                      sample_interval_s=sample, fcd_period_s=0, type_map=tmap), progress=False)
        c1, w1 = time.process_time(), time.perf_counter()
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        child = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
        return c1 - c0 + child, w1 - w0
    finally:
        shutil.rmtree(out, ignore_errors=True)


def in_process(a: argparse.Namespace) -> dict:
    sys.path.insert(0, str(ROOT))
    # warm imports (pandas/pyarrow/libsumo) outside the timed region
    import pandas  # noqa: F401  (pyarrow imports it on first array conversion)
    import pyarrow.csv  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    import platoonctl.sumo.adapter  # noqa: F401  (imports libsumo)

    results = {}
    for case in a.cases:
        sc, sample, policy, target, label = CASES[case]
        cfg = SCENARIOS / sc / "scenario.sumocfg"
        b_cpu, b_wall, o_cpu, o_wall = [], [], [], []
        for _ in range(a.pairs):
            c, w = bare(cfg, a.end)
            b_cpu.append(c)
            b_wall.append(w)
            c, w = ours(cfg, sample, a.end, policy)
            o_cpu.append(c)
            o_wall.append(w)
        med = statistics.median
        res = {
            "label": label, "target": target, "policy": policy,
            "bare_cpu_s": b_cpu, "ours_cpu_s": o_cpu, "bare_wall_s": b_wall,
            "ours_wall_s": o_wall,
            "ratio_cpu": med(o_cpu) / med(b_cpu), "ratio_wall": med(o_wall) / med(b_wall),
        }
        results[case] = res
        print(f"{case} {label}: bare {med(b_cpu):.2f} s CPU ({med(b_wall):.2f} wall), "
              f"platoonctl run {med(o_cpu):.2f} s CPU ({med(o_wall):.2f} wall) -> "
              f"{res['ratio_cpu']:.2f}x CPU, {res['ratio_wall']:.2f}x wall "
              f"(target {'<= ' + format(target) + 'x' if target else 'none'})", flush=True)
    return results


def cases_text() -> str:
    """The cases and targets of --help, from CASES (issue 19's targets)."""
    import textwrap

    lines = ["Cases (issue 19 targets, whole process, ratio of medians ours/bare):"]
    for case, (_sc, _sample, _policy, target, _label) in CASES.items():
        tgt = f"target <= {target:.1f}x" if target else "no target"
        body = textwrap.wrap(DESCRIPTIONS[case], 66)
        lines += [f"  {case}  {body[0]}", *(f"     {b}" for b in body[1:])]
        lines[-1] = f"{lines[-1]:<73}{tgt}" if len(lines[-1]) < 73 else lines[-1] + f"  {tgt}"
    lines.append(f"Other targets: start-up (process start -> first simulation step) <= "
                 f"{STARTUP_TARGET_S:g} s;")
    lines.append(f"peak RSS <= bare sumo's + {RSS_MARGIN_MB:g} MB "
                 f"({'/'.join(sorted(p.upper() for p in RSS_POLICIES))} runs: A-D, F).")
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__ + "\n" + cases_text(),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", "--reps", type=int, default=5,
                    help="counted rounds per case, after one warm-up round (default 5)")
    ap.add_argument("--end", type=float, default=None,
                    help="simulated end [s] (default: the scenario's)")
    ap.add_argument("--cases", default="ABCDEF", help="any of ABCDEFT (default ABCDEF)")
    ap.add_argument("--checkout", type=Path, action="append", default=None, metavar="DIR",
                    help="run ours from this checkout (repeatable; default: this tool's)")
    ap.add_argument("--no-check-cache", action="store_true",
                    help="ours repeats its preflight `sumo` check every run (a first run's "
                         "cost; default: the check's cache, filled in the warm-up round)")
    ap.add_argument("--no-noop", action="store_true", help="skip the no-op start-up figures")
    ap.add_argument("--in-process", action="store_true",
                    help="the older mode: platoonctl's run() in this process")
    ap.add_argument("--json", type=Path, default=None, help="every raw figure, as JSON")
    a = ap.parse_args(argv)
    bad = sorted(set(a.cases) - set(CASES))
    if bad:
        ap.error(f"--cases: unknown case(s) {''.join(bad)} (known: {''.join(CASES)})")
    if a.pairs < 1:
        ap.error("--pairs must be >= 1")
    if a.end is not None and a.end <= 0:
        ap.error("--end must be > 0")
    if a.in_process and a.checkout:
        ap.error("--checkout is for the whole-process mode")
    return a


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    results = in_process(a) if a.in_process else whole_process(a)
    if a.json:
        _write_json(a.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
