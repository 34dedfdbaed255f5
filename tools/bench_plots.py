"""Benchmark: the cost of a run's pictures (platoonctl/run_plots.py) beside the run's own.

    python tools/bench_plots.py [--scenario paper_p10] [--repeats 5] [--run-dir DIR]

Runs ``platoonctl run SCENARIO --no-plots --fcd-period 0`` once as a subprocess (its wall and
CPU time: user + sys of the child, os.wait4), unless --run-dir names a finished run, then
draws its pictures --repeats times as ``platoonctl plot RUN_DIR --out TMP`` (a whole process:
start-up and matplotlib's import included, as a user pays them) and --repeats times as ``run``
draws them (a fresh process that first loads what a finished run has loaded, numpy, pyarrow and
platoonctl's recorder, then times ``write_pictures`` alone, matplotlib's import included).
Medians; the load average at the start and the end.  Target (issue 28): the pictures of paper_p10 in <= 2 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 2.0


def _spawn(cmd: list[str]) -> tuple[float, float]:
    """(wall, CPU) of a child run to its exit."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"bench_plots: {' '.join(cmd)} failed: {proc.stderr.read().decode()}")
    return wall, ru.ru_utime + ru.ru_stime


#: a fresh process that loads what a finished run has loaded, then times the pictures alone
AFTER_RUN = ("import sys, time\n"
             "import numpy, pyarrow.parquet, platoonctl.sumo.recorder\n"
             "from pathlib import Path\n"
             "from platoonctl.run_plots import write_pictures\n"
             "w0, c0 = time.perf_counter(), time.process_time()\n"
             "write_pictures(Path(sys.argv[1]), Path(sys.argv[2]))\n"
             "print(time.perf_counter() - w0, time.process_time() - c0)\n")


def _after_run(run_dir: Path, out: Path) -> tuple[float, float]:
    """(wall, CPU) of the pictures as ``run`` draws them: matplotlib's import included, the
    interpreter's start-up and the run's own imports not."""
    r = subprocess.run([sys.executable, "-c", AFTER_RUN, str(run_dir), str(out)],
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                       text=True, check=True)
    wall, cpu = (float(x) for x in r.stdout.split())
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper_p10")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--run-dir", type=Path, default=None,
                    help="a finished run to draw (default: run --scenario first)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    print(f"load average at start: {os.getloadavg()[0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-plots-") as tmp:
        run_dir = args.run_dir
        if run_dir is None:
            run_dir = Path(tmp) / "run"
            rw, rc = _spawn([sys.executable, "-m", "platoonctl", "run", args.scenario,
                             "--no-plots", "--no-progress", "--fcd-period", "0", "--out",
                             str(run_dir)])
            print(f"run {args.scenario}: {rw:.1f} s wall, {rc:.1f} s CPU", flush=True)
        fresh = [_spawn([sys.executable, "-m", "platoonctl", "plot", str(run_dir), "--out",
                         str(Path(tmp) / f"f{k}")]) for k in range(args.repeats)]
        after = [_after_run(run_dir, Path(tmp) / f"a{k}") for k in range(args.repeats)]
    for label, xs in (("platoonctl plot (whole process)", fresh),
                      ("the pictures as run draws them", after)):
        w = statistics.median(x[0] for x in xs)
        c = statistics.median(x[1] for x in xs)
        print(f"{label}: median {w:.2f} s wall, {c:.2f} s CPU over {len(xs)} "
              f"(wall {min(x[0] for x in xs):.2f}-{max(x[0] for x in xs):.2f} s); "
              f"target <= {TARGET_S:g} s", flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
