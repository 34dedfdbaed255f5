"""Train Stable-Baselines3 PPO on the SUMO env's Gymnasium face (docs/envs.md).

    pip install stable-baselines3
    python docs/examples/sb3_sumo.py --steps 2048 --out /tmp/sb3_sumo

Every step is one decision round of one *ego* connected vehicle in a real libsumo run of the
bundled ``tiny`` scenario (the others hold PS2's rule); the reward is the round's measured
reward against PS2 on the same type order and SUMO seed.  The trained SB3 policy is then
deployed as a platoonctl policy object (``SB3Policy``: every C vehicle asks it) and scored on a
fresh episode of the PettingZoo face, next to PS2 (whose reward is exactly 0 by definition).
tests/envs/test_sb3_example.py runs it with a few steps.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def make_env(work: Path):
    import gymnasium as gym

    import platoonctl.envs  # noqa: F401  (registers platoonctl/Sumo-v0)

    # tiny: 10 vehicles, 60 s; 10 rounds of 3 s from 30 s on (warm-up under PS2)
    return gym.make("platoonctl/Sumo-v0", scenarios=("tiny",), rounds=10, round_s=3.0,
                    n_orders=4, work=str(work / "env"), cache=str(work / "baselines"))


class SB3Policy:
    """A trained SB3 model as a platoonctl policy: ``act`` on the C rows' observations."""

    name = "sb3"
    label = "sb3-ppo"
    obs_version = 1

    def __init__(self, model) -> None:
        self.model = model

    def act(self, obs: np.ndarray) -> np.ndarray:
        a, _ = self.model.predict(np.asarray(obs, np.float32), deterministic=True)
        return np.asarray(a, dtype=np.int8).reshape(-1)


def evaluate(policy, work: Path, seed: int) -> float:
    """Return of one fresh episode of the PettingZoo face with every agent on ``policy``."""
    from platoonctl.envs.sumo_config import SumoEnvConfig
    from platoonctl.envs.sumo_parallel import SumoParallelEnv

    cfg = SumoEnvConfig(scenarios=("tiny",), rounds=10, round_s=3.0, n_orders=None)
    env = SumoParallelEnv(cfg, work=work / "eval", cache=work / "baselines")
    try:
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while env.agents:
            names = list(env.agents)
            a = policy.act(np.stack([obs[n] for n in names]))
            obs, rew, *_ = env.step(dict(zip(names, (int(x) for x in a), strict=True)))
            total += next(iter(rew.values()), 0.0)
        return total
    finally:
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2048, help="SB3 environment steps")
    ap.add_argument("--n-steps", type=int, default=256, help="PPO rollout length")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="sb3_sumo", help="output folder")
    a = ap.parse_args()
    from stable_baselines3 import PPO

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(out)
    model = PPO("MlpPolicy", env, n_steps=a.n_steps, batch_size=min(64, a.n_steps),
                n_epochs=4, seed=a.seed, verbose=0, device="cpu")
    model.learn(total_timesteps=a.steps)
    model.save(out / "sb3_ppo")
    env.close()
    res = {"steps": int(model.num_timesteps), "sb3_return": evaluate(SB3Policy(model), out, 99),
           "ps2_return": 0.0}
    (out / "result.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
