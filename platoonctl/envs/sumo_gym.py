"""Gymnasium face of the SUMO env for single-policy trainers (Stable-Baselines3 and the like).

One *ego* agent: at ``reset`` one C vehicle of the first decision round is drawn (from the
env's ``np_random``); it acts, every other C vehicle holds the ``fallback`` policy (the
shipped rule the ego's choices are judged against).  Observation ``Box(0, 1, (D,))`` (the
controller's 11 or 16 fields of the ego), action ``Discrete(2)``, reward = the round's
measured reward (``sumo_measure``).  ``terminated`` when the ego leaves the road; ``truncated``
after the K-th round.

Why this view: SB3's algorithms need one fixed observation and action space per env and
cannot take a variable number of agents; a padded joint action (one bit per possible
vehicle) would make them learn one joint policy over an arbitrary vehicle numbering rather
than the shared local rule the controller deploys.  The ego's policy *is* that local rule, and
trained ego by ego it is the one a controller can run for every vehicle.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from platoonctl.envs.sumo_config import SumoEnvConfig, draw_episode
from platoonctl.envs.sumo_parallel import SumoParallelEnv


class SumoEgoEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, cfg: SumoEnvConfig | None = None, work: str | None = None,
                 cache: str | None = None) -> None:
        self.par = SumoParallelEnv(cfg, work=work, cache=cache)
        self.cfg = self.par.cfg
        self.observation_space = self.par.observation_space("")
        self.action_space = gym.spaces.Discrete(2)
        self.ego: str | None = None
        self._obs = np.zeros(self.observation_space.shape, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        opts = dict(options or {})
        for _ in range(100):  # a draw whose first round has no agent: the next one
            opts["draw"] = draw_episode(self.np_random, self.cfg)
            obs, infos = self.par.reset(options=opts)
            if self.par.agents:
                break
        else:
            raise RuntimeError("reset: 100 draws without a connected vehicle on the road")
        self.ego = self.par.agents[int(self.np_random.integers(len(self.par.agents)))]
        self._obs = obs[self.ego]
        return self._obs.copy(), self._info(infos[self.ego])

    def step(self, action: Any):
        assert self.ego is not None, "step: call reset first"
        obs, rew, term, trunc, infos = self.par.step({self.ego: int(action)})
        self._obs = obs.get(self.ego, self._obs)
        r = float(rew.get(self.ego, 0.0))
        return (self._obs.copy(), r, bool(term.get(self.ego, True)),
                bool(trunc.get(self.ego, False)), self._info(infos.get(self.ego, {})))

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        return {**info, "ego": self.ego, "draw": self.par.draw}

    def close(self) -> None:
        self.par.close()
