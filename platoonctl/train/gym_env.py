"""Gymnasium faces of the batched env: a ``VectorEnv`` (E episodes) and a single-episode
``Env`` view (for ``gymnasium.utils.env_checker.check_env`` and single-agent libraries).

The joint action of one episode is ``MultiBinary(N)`` (one bit per vehicle, H bits ignored);
the observation is ``Box(0, 1, (N, 11))``, all vehicles' 11-dim observations in road order.
Which rows are agents (C vehicles) is in ``info["action_mask"]``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from platoonctl.core.observation import obs_dim
from platoonctl.train.env import EnvConfig, TopoVecEnv


def _spaces(n: int, dim: int = 11) -> tuple[gym.spaces.Box, gym.spaces.MultiBinary]:
    obs = gym.spaces.Box(0.0, 1.0, shape=(n, dim), dtype=np.float32)
    return obs, gym.spaces.MultiBinary(n)


class PlatoonVectorEnv(VectorEnv):
    """E episodes in lock step; auto-resets on the step after the last round (next-step mode)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, cfg: EnvConfig | None = None, seed: int | None = None) -> None:
        self.env = TopoVecEnv(cfg, seed)
        self.num_envs = self.env.cfg.n_episodes
        self.single_observation_space, self.single_action_space = _spaces(
            self.env.cfg.n_vehicles, obs_dim(self.env.cfg.obs_version))
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed)
        self._needs_reset = False
        return obs.copy(), {**info, "action_mask": self.env.agent_mask.copy()}

    def step(self, actions):
        if self._needs_reset:  # next-step autoreset: this step only resets
            obs, info = self.reset()
            z = np.zeros(self.num_envs, dtype=bool)
            return obs, np.zeros(self.num_envs), z, z.copy(), info
        obs, r, term, trunc, info = self.env.step(actions)
        self._needs_reset = bool(term.all())
        return obs.copy(), r, term, trunc, {**info, "action_mask": self.env.agent_mask.copy()}


class PlatoonEnv(gym.Env):
    """One episode of the batched env (E = 1) as a plain ``gymnasium.Env``."""

    metadata = {"render_modes": []}

    def __init__(self, cfg: EnvConfig | None = None) -> None:
        cfg = (cfg or EnvConfig()).with_(n_episodes=1)
        self.env = TopoVecEnv(cfg)
        self.observation_space, self.action_space = _spaces(cfg.n_vehicles, obs_dim(cfg.obs_version))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # derive the env's stream from Gymnasium's np_random so reset(seed) is reproducible
        obs, info = self.env.reset(seed=int(self.np_random.integers(2**63)))
        return obs[0].copy(), self._scalar(info)

    def step(self, action: Any):
        a = np.asarray(action, dtype=np.int8)[None, :]
        obs, r, term, trunc, info = self.env.step(a)
        return obs[0].copy(), float(r[0]), bool(term[0]), bool(trunc[0]), self._scalar(info)

    def _scalar(self, info: dict) -> dict[str, Any]:
        out: dict[str, Any] = {k: float(v[0]) for k, v in info.items()}
        out["action_mask"] = self.env.agent_mask[0].copy()
        return out
