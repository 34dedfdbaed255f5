"""Benchmark the exact oracle: 200 sequences x 1000 vehicles at 25 % of each type, one core.

Median of 3 runs, side by side with evaluating PS2 (build_topology + sequence_metrics) on the
same batch, so the figure is also given as a ratio.

    PYTHONPATH=$PWD python tools/bench_oracle.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoonctl.core import (  # noqa: E402
    MetricConfig,
    Penetration,
    TopologyConfig,
    build_topology,
    sample_types,
    sequence_metrics,
)
from platoonctl.core.oracle import solve_oracle  # noqa: E402

E, N, REPEATS = 200, 1000, 3


def _median_time(fn) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    types = sample_types(np.random.default_rng(0), E, N, Penetration())
    print(f"{E} sequences x {N} vehicles, 25 % of each type, median of {REPEATS}")
    for v_e in (20.0, 21.0):
        mc = MetricConfig(v_e=v_e)
        for l_max in (None, 10):
            tc = TopologyConfig(l_max=l_max)
            t_ps2 = _median_time(
                lambda tc=tc, mc=mc: sequence_metrics(
                    build_topology(types, None, tc, v_e=mc.v_e), mc
                )
            )
            t_orc = _median_time(lambda tc=tc, mc=mc: solve_oracle(types, tc, mc))
            r = solve_oracle(types, tc, mc).reward.mean()
            print(
                f"v_e={v_e:4.1f} l_max={str(l_max):4s}  oracle {t_orc:6.2f} s  "
                f"PS2 eval {t_ps2 * 1e3:7.1f} ms  ratio {t_orc / t_ps2:6.0f}x  "
                f"mean reward {r:.4f}"
            )


if __name__ == "__main__":
    main()
