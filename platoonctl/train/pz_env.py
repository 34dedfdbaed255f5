"""PettingZoo ``ParallelEnv`` face: one episode, the agents are its C vehicles.

Agent names are ``veh_<episode>_<position>`` (position in road order, 0 = front), so a name is
never reused, not even across resets.  Every agent shares one ``Box(0, 1, (11,))`` observation
space and one ``Discrete(2)`` action space (the same objects on every call).  ``state()`` is the
global feature vector of ``env.global_state`` (mean C observation, C share, round / K).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from platoonctl.core.observation import obs_dim
from platoonctl.train.env import STATE_DIM, EnvConfig, TopoVecEnv, global_state


class PlatoonParallelEnv(ParallelEnv):
    metadata = {"name": "platoonctl_hybrid_platooning_v1", "render_modes": []}

    def __init__(self, cfg: EnvConfig | None = None, seed: int | None = None) -> None:
        cfg = (cfg or EnvConfig()).with_(n_episodes=1)
        self.env = TopoVecEnv(cfg, seed)
        self._obs_space = gym.spaces.Box(0.0, 1.0, shape=(obs_dim(cfg.obs_version),), dtype=np.float32)
        self._act_space = gym.spaces.Discrete(2)
        self.state_space = gym.spaces.Box(  # STATE_DIM for version 1
            0.0, 1.0, shape=(obs_dim(cfg.obs_version) + STATE_DIM - 11,), dtype=np.float32)
        self._episode = -1
        self._pos: np.ndarray = np.zeros(0, dtype=np.int64)
        self.possible_agents: list[str] = []
        self.agents: list[str] = []
        self._obs: np.ndarray = np.zeros((1, cfg.n_vehicles, obs_dim(cfg.obs_version)), np.float32)

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> gym.spaces.Discrete:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed)
        if seed is not None:
            self._act_space.seed(seed)
        self._episode += 1
        self._pos = np.flatnonzero(self.env.agent_mask[0])
        self.possible_agents = [f"veh_{self._episode}_{p}" for p in self._pos]
        self.agents = list(self.possible_agents)
        self._obs = obs
        return self._per_agent(obs), {a: self._info(info) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        a = np.zeros((1, self.env.cfg.n_vehicles), dtype=np.int8)
        for name, p in zip(self.possible_agents, self._pos, strict=True):
            if name in actions:
                a[0, p] = int(actions[name])
        obs, r, term, trunc, info = self.env.step(a)
        self._obs = obs
        names = self.agents
        out = (
            self._per_agent(obs),
            dict.fromkeys(names, float(r[0])),
            dict.fromkeys(names, bool(term[0])),
            dict.fromkeys(names, bool(trunc[0])),
            {n: self._info(info) for n in names},
        )
        if term[0] or trunc[0]:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        return global_state(self._obs, self.env.agent_mask, self.env.round, self.env.cfg.rounds)[0]

    def _per_agent(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        rows = obs[0, self._pos]
        return {n: rows[i].copy() for i, n in enumerate(self.agents)}

    @staticmethod
    def _info(info: dict) -> dict[str, float]:
        return {k: float(v[0]) for k, v in info.items()}
