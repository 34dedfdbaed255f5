"""Measure how fast every long-running command stops on a signal to its process group.

    python tools/stop_latency.py [--tries 5] [--commands run,train,...] [--signal INT|TERM]
                                 [--delay LO:HI] [--checkout DIR] [--json FILE]

Each try starts ``python -m platoonctl COMMAND ...`` (a small but long configuration, below) in
a new session, waits until it has worked for a while (its first worker process or output, then
a random delay in --delay, so signals land in different phases), sends the signal to the whole
process group (as Ctrl-C in a terminal does), and polls /proc every 10 ms:

- ``exit_s``: signal -> the command's own process has exited (its exit code is recorded);
- ``all_s``: signal -> no process of the group is left (workers included);
- ``before`` / ``after``: processes in the group just before the signal and 0.5 s after the
  command exited (``after`` > 0: a worker outlived its command);
- ``late``: processes that first appeared after the signal (a worker started after it).

A try with ``all_s`` > 2 s, ``after`` > 0, ``late`` > 0 or an exit code other than 128 + the
signal misses the target (issue 27: every command stops within 2 s, every worker included,
no worker started after the signal).  A try that does not stop within 60 s is killed (SIGKILL
to the group this tool started) and reported as a hang.  Medians and maxima per command.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ["--n", "20", "--episodes-per-iter", "2", "--rounds", "2", "--val-episodes", "2",
         "--threads", "1", "--no-progress"]

#: command -> (argv after "platoonctl", readiness: "workers" = a pool worker is running,
#: a path relative to --out = it exists); each runs far longer than a try needs
COMMANDS: dict[str, tuple[list[str], str]] = {
    "run": (["run", "paper_p10", "--fcd-period", "0", "--no-progress", "--out", "{out}"],
            "{out}.partial/config.json"),
    "evaluate": (["evaluate", "--policy", "drl", "--seeds", "100000", "--n", "200",
                  "--no-oracle", "--out", "{out}"], "start"),
    "train": (["train", "--iterations", "100000", *TRAIN, "--out", "{out}"],
              "{out}.partial/progress.csv"),
    "generalization": (["experiment", "generalization", "--trials", "400000", "--n", "200",
                        "--chunk", "100", "--policies", "ps2,ps1", "--workers", "2",
                        "--no-progress", "--out", "{out}"], "workers"),
    "sensitivity": (["experiment", "sensitivity", "--sequences", "100000", "--n", "200",
                     "--workers", "2", "--no-progress", "--out", "{out}"], "workers"),
    "disturbance": (["experiment", "disturbance", "--quick", "--penetrations", "0.1,0.2",
                     "--replications", "4", "--policies", "ps2,ps1", "--workers", "2",
                     "--no-progress", "--no-plots", "--out", "{out}"], "workers"),
    "validate": (["experiment", "validate", "--quick", "--no-progress", "--workers", "2",
                  "--out", "{out}"], "start"),
    # validate's strings run in the command's own process first (~50 s), then its grid's pool
    "validate-grid": (["experiment", "validate", "--quick", "--no-progress", "--workers", "2",
                       "--out", "{out}"], "workers"),
    "faults": (["experiment", "faults", "--sequences", "100000", "--n", "100", "--no-sumo",
                "--workers", "2", "--no-progress", "--out", "{out}"], "workers"),
}


def _group(pgid: int) -> set[int]:
    """Every live (not zombie) process whose process group is ``pgid``."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.add(int(d.name))
    return out


def _ready(how: str, proc: subprocess.Popen, t0: float) -> bool:
    if how == "start":
        return time.monotonic() - t0 > 3.0  # past the imports and the checks
    if how == "workers":
        return len(_group(proc.pid)) >= 4  # the command, the resource tracker, 2 workers
    return Path(how).exists()


def one_try(name: str, sig: int, delay: tuple[float, float], env: dict, tmp: Path) -> dict:
    """One start, signal and stop of command ``name`` in ``tmp`` (see the module's doc)."""
    argv, ready = COMMANDS[name]
    out = tmp / f"{name}_{time.monotonic_ns()}"
    argv = [a.format(out=out) for a in argv]
    ready = ready.format(out=out)
    proc = subprocess.Popen([sys.executable, "-m", "platoonctl", *argv], cwd=tmp, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        return _measure(name, proc, ready, sig, delay)
    finally:  # this tool stopped (Ctrl-C, SIGTERM): no command of its own left running
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _measure(name: str, proc: subprocess.Popen, ready: str, sig: int,
             delay: tuple[float, float]) -> dict:
    t0 = time.monotonic()
    while not _ready(ready, proc, t0):
        if proc.poll() is not None:
            return {"command": name, "error": f"ended before the signal, rc {proc.returncode}: "
                    f"{proc.stderr.read().strip()[-300:]}"}
        if time.monotonic() - t0 > 300:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"command": name, "error": "never became ready"}
        time.sleep(0.05)
    time.sleep(random.uniform(*delay))
    if proc.poll() is not None:
        return {"command": name, "error": f"ended before the signal, rc {proc.returncode}"}
    seen = _group(proc.pid)
    before = len(seen)
    ts = time.monotonic()
    os.killpg(proc.pid, sig)
    exit_s = all_s = None
    late: set[int] = set()
    hang = False
    while True:
        now = time.monotonic()
        alive = _group(proc.pid)
        late |= alive - seen
        if exit_s is None and proc.poll() is not None:
            exit_s = now - ts
        if exit_s is not None and not alive:
            all_s = now - ts
            break
        if now - ts > 60:
            hang = True
            os.killpg(proc.pid, signal.SIGKILL)  # the group this tool started
            proc.wait()
            break
        time.sleep(0.01)
    after = 0
    if not hang and all_s is None:
        time.sleep(0.5)
        after = len(_group(proc.pid))
    err = proc.stderr.read().strip().splitlines()
    return {"command": name, "rc": proc.returncode, "exit_s": exit_s, "all_s": all_s,
            "before": before, "after": after, "late": len(late), "hang": hang,
            "stderr": err[-1] if err else "", "stderr_lines": err}


def summarise(rows: list[dict], sig: int) -> list[dict]:
    out = []
    for name in dict.fromkeys(r["command"] for r in rows):
        ok = [r for r in rows if r["command"] == name and "error" not in r]
        if not ok:
            out.append({"command": name, "tries": 0})
            continue
        all_s = [r["all_s"] if r["all_s"] is not None else float("inf") for r in ok]
        exit_s = [r["exit_s"] if r["exit_s"] is not None else float("inf") for r in ok]
        out.append({
            "command": name, "tries": len(ok),
            "exit_median_s": statistics.median(exit_s), "exit_max_s": max(exit_s),
            "all_median_s": statistics.median(all_s), "all_max_s": max(all_s),
            "procs_before": max(r["before"] for r in ok),
            "procs_after": max(r["after"] for r in ok),
            "late_workers": sum(r["late"] for r in ok),
            "bad_rc": sum(r["rc"] != 128 + sig for r in ok),
            "hangs": sum(r["hang"] for r in ok),
            "met": all(a <= 2.0 for a in all_s) and not any(
                r["after"] or r["late"] or r["rc"] != 128 + sig for r in ok)})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tries", type=int, default=5)
    ap.add_argument("--commands", default=",".join(COMMANDS))
    ap.add_argument("--signal", choices=["INT", "TERM"], default="INT")
    ap.add_argument("--delay", default="0.5:3", help="LO:HI seconds after ready [s]")
    ap.add_argument("--checkout", type=Path, default=ROOT,
                    help="the platoonctl checkout measured (PYTHONPATH)")
    ap.add_argument("--seed", type=int, default=0, help="of the delays")
    ap.add_argument("--json", type=Path, default=None, help="write every try here")
    a = ap.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the finally of one_try runs
    random.seed(a.seed)
    sig = getattr(signal, f"SIG{a.signal}")
    lo, hi = (float(x) for x in a.delay.split(":"))
    env = {**os.environ, "PYTHONPATH": str(a.checkout), "PYTHONUNBUFFERED": "1"}
    names = [c.strip() for c in a.commands.split(",") if c.strip()]
    rows = []
    with tempfile.TemporaryDirectory(prefix="stop-latency-") as tmp:
        for k in range(a.tries):
            for name in names:  # interleaved: a load spike hits every command alike
                r = one_try(name, sig, (lo, hi), env, Path(tmp))
                rows.append(r)
                print(json.dumps({"try": k, **{k2: v for k2, v in r.items()
                                                if k2 != "stderr_lines"}}), flush=True)
    summ = summarise(rows, sig)
    print(f"\n{'command':<15}{'tries':>6}{'exit med':>9}{'max':>7}{'all med':>9}{'max':>7}"
          f"{'procs':>7}{'after':>6}{'late':>5}{'bad rc':>7}{'hangs':>6}  met")
    for s in summ:
        if not s["tries"]:
            print(f"{s['command']:<15}{0:>6}  (no try reached the signal)")
            continue
        print(f"{s['command']:<15}{s['tries']:>6}{s['exit_median_s']:>9.2f}{s['exit_max_s']:>7.2f}"
              f"{s['all_median_s']:>9.2f}{s['all_max_s']:>7.2f}{s['procs_before']:>7}"
              f"{s['procs_after']:>6}{s['late_workers']:>5}{s['bad_rc']:>7}{s['hangs']:>6}"
              f"  {'yes' if s['met'] else 'NO'}")
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; checkout "
          f"{a.checkout}; SIG{a.signal}; delay {a.delay} s after ready")
    if a.json:
        a.json.write_text(json.dumps({"tries": rows, "summary": summ}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
