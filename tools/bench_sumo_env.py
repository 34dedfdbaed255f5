"""Throughput of the SUMO env (docs/envs.md): decision rounds/s and agent-steps/s at 1 and 2
workers, the analytic env's beside it, and the env's per-step cost over a bare libsumo loop.

    python tools/bench_sumo_env.py [--scenario paper_p20] [--episodes 4] [--repeats 3]
                                   [--rounds 4] [--round 150] [--json OUT.json]

* per-step overhead: one process, the same draw; ``bare`` = ``SumoAdapter.raw_step`` for the
  run's steps on the run's own SUMO arguments (no controller, no reads); ``env`` = the env's
  episode loop (``SumoEpisode.timing``: ``simulate`` with the controller, the held actions and
  the reward's meter), agents acting with ``--policy``'s rule each round.  Thread CPU time
  (a shared machine's load inflates wall time unevenly; the waits for the caller's actions
  cost none), ratio of the medians over ``repeats``, bare and env alternating.
* throughput: ``SumoVecEnv`` with W = 1 and 2 workers, ``episodes`` episodes each (PS2
  baselines computed beforehand: a training's cache hit), wall time from reset to the last
  round; agent-steps = agents that acted, summed over rounds.
* analytic: ``TopoVecEnv`` (E = 32, N = 100, K = 4) rounds/s and agent-steps/s, 1 process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.envs.sumo_config import Draw, SumoEnvConfig  # noqa: E402


def bare_loop_s(ep, draw: Draw) -> tuple[float, int]:
    """Seconds of a bare libsumo step loop over the run's steps (the env's own SUMO args)."""
    from platoonctl.sumo.runner import _adapter

    sim = ep._setup(draw, ep.fallback)
    adapter = _adapter(sim["rc"], sim["plan"], None, sim["out"])
    adapter.start(sim["args"], stderr_path=sim["out"] / "sumo.stderr")
    n = sim["plan"].n_steps
    step = adapter.raw_step
    try:
        t0 = time.thread_time()
        for _ in range(n):
            step()
        return time.thread_time() - t0, n
    finally:
        adapter.close()


def env_loop_s(ep, draw: Draw, policy) -> tuple[float, int]:
    """Seconds of the env's episode loop (agents act with ``policy``'s rule each round)."""
    d = ep.start(draw)
    while not d.done:
        a = policy.act(d.obs) if len(d.agents) else []
        d = ep.step(dict(zip(d.agents, (int(x) for x in a), strict=True)))
    return ep.timing["loop_cpu_s"], int(ep.timing["steps"])


def overhead(cfg: SumoEnvConfig, draw: Draw, repeats: int, policy_name: str) -> dict:
    from platoonctl.envs.sumo_episode import SumoEpisode
    from platoonctl.policy.base import resolve_policy

    pol = resolve_policy(policy_name, cfg.dynamics)
    with tempfile.TemporaryDirectory() as tmp:
        ep = SumoEpisode(cfg, Path(tmp))
        ep.baseline(draw)
        bare, env = [], []
        for _ in range(repeats):  # side by side, alternating
            b, n = bare_loop_s(ep, draw)
            e, m = env_loop_s(ep, draw, pol)
            bare.append(b / n)
            env.append(e / m)
        ep.close()
    mb, me = statistics.median(bare), statistics.median(env)
    return {"bare_us_per_step": mb * 1e6, "env_us_per_step": me * 1e6, "ratio": me / mb,
            "repeats": repeats, "steps": n, "policy": policy_name,
            "ratios": [e / b for e, b in zip(env, bare, strict=True)]}


def throughput(cfg: SumoEnvConfig, workers: int, episodes: int, seed: int) -> dict:
    from platoonctl.envs.workers import SumoVecEnv

    with tempfile.TemporaryDirectory() as tmp:
        env = SumoVecEnv(cfg, workers=workers, seed=seed, work=tmp)
        try:
            rng = np.random.default_rng(seed)
            draws = [Draw(cfg.scenarios[0], 1 + i, 42 + i) for i in range(episodes)]
            for s in range(0, episodes, workers):  # the baselines, not timed
                env.reset(draws=draws[s:s + workers])
                for _ in range(cfg.rounds):
                    env.step(env.agent_mask.astype(np.int8))
            rounds = agent_steps = 0
            t0 = time.perf_counter()
            for s in range(0, episodes, workers):
                env.reset(draws=draws[s:s + workers])
                for _ in range(cfg.rounds):
                    mask = env.agent_mask
                    agent_steps += int(mask.sum())
                    env.step((rng.random(mask.shape) < 0.5) & mask)
                    rounds += workers
            wall = time.perf_counter() - t0
        finally:
            env.close()
    return {"workers": workers, "episodes": episodes, "wall_s": wall,
            "rounds_per_s": rounds / wall, "agent_steps_per_s": agent_steps / wall}


def analytic(seed: int, iters: int = 20) -> dict:
    from platoonctl.train.env import EnvConfig, TopoVecEnv

    env = TopoVecEnv(EnvConfig(n_episodes=32, n_vehicles=100, rounds=4), seed=seed)
    rounds = agent_steps = 0
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    for _ in range(iters):
        env.reset()
        for _ in range(4):
            mask = env.agent_mask
            agent_steps += int(mask.sum())
            env.step((rng.random(mask.shape) < 0.5) & mask)
            rounds += 32
    wall = time.perf_counter() - t0
    return {"workers": 1, "episodes": 32 * iters, "wall_s": wall, "rounds_per_s": rounds / wall,
            "agent_steps_per_s": agent_steps / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper_p20")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--round", type=float, default=150.0)
    ap.add_argument("--end", type=float, default=None, help="run end [s] (default: the scenario's)")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--policy", default="drl-sumo-analytic",
                    help="the agents' rule in the overhead loop")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    pol_version = 2 if a.policy.startswith("drl") else 1
    cfg = SumoEnvConfig(scenarios=(a.scenario,), rounds=a.rounds, round_s=a.round,
                        obs_version=pol_version, end_s=a.end)
    out = {"machine": "2-core AMD EPYC, shared (other helpers' jobs running)",
           "scenario": a.scenario, "rounds": a.rounds, "round_s": a.round, "end_s": a.end}
    out["overhead"] = overhead(cfg, Draw(a.scenario, 1, 42), a.repeats, a.policy)
    print(json.dumps(out["overhead"]), flush=True)
    out["throughput"] = [] if a.skip_throughput else [
        throughput(cfg, w, a.episodes, 1) for w in (1, 2)]
    out["analytic"] = analytic(1)
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    print("\n| env | workers | decision rounds/s | agent-steps/s |\n|---|---|---|---|")
    for r in out["throughput"]:
        print(f"| SUMO {a.scenario} | {r['workers']} | {r['rounds_per_s']:.3f} | "
              f"{r['agent_steps_per_s']:.1f} |")
    r = out["analytic"]
    print(f"| analytic N=100 | 1 | {r['rounds_per_s']:.0f} | {r['agent_steps_per_s']:.0f} |")
    o = out["overhead"]
    print(f"\nper step: bare libsumo {o['bare_us_per_step']:.1f} us, env "
          f"{o['env_us_per_step']:.1f} us, ratio {o['ratio']:.2f} (median of {o['repeats']})")


if __name__ == "__main__":
    main()
