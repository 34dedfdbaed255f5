"""Throughput of the analytic training env in agent-decisions per second.

An agent-decision is one C vehicle choosing join/stay in one round.  Times full episodes
(reset: sequence draw, PS2 baseline, round-0 observations; then K steps with random actions),
median of repeats, for a few batch sizes.  Target: >= 1e6 agent-decisions/s.

    PYTHONPATH=. python tools/bench_env.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from platoonctl.train.env import EnvConfig, TopoVecEnv


def bench(n_episodes: int, rounds: int, repeats: int) -> tuple[float, float]:
    env = TopoVecEnv(EnvConfig(n_episodes=n_episodes, rounds=rounds), seed=0)
    rng = np.random.default_rng(1)
    rates, step_rates = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        env.reset()
        t1 = time.perf_counter()
        n = 0
        for _ in range(rounds):
            env.step(rng.integers(0, 2, size=env.types.shape, dtype=np.int8))
            n += int(env.agent_mask.sum())
        t2 = time.perf_counter()
        rates.append(n / (t2 - t0))
        step_rates.append(n / (t2 - t1))
    return float(np.median(rates)), float(np.median(step_rates))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=4)
    a = ap.parse_args()
    print(f"N = 1000, 25 % of each type, K = {a.rounds} rounds, median of {a.repeats}")
    print(f"{'episodes':>9} {'decisions/s (episodes)':>24} {'decisions/s (steps only)':>26}")
    for e in (16, 64, 256):
        full, steps = bench(e, a.rounds, a.repeats)
        print(f"{e:>9} {full:>24,.0f} {steps:>26,.0f}")


if __name__ == "__main__":
    main()
