"""PettingZoo ``ParallelEnv`` over libsumo: one agent per connected vehicle on the road.

* Agents are the C vehicles (CAV, CHV) present at a decision round, named by their SUMO id, the
  disturbance vehicle excepted (the controller never commands it).  ``possible_agents`` are
  the C vehicles PS2's run of the same draw has at its decision rounds (the reward's baseline
  run, see ``sumo_measure``); a vehicle this run has and PS2's has not is appended when it
  appears, and once the episode ends ``possible_agents`` are exactly the agents that took part.
* Observation: the controller's own (``core.observation``, 11 fields, 16 for version 2), built
  from the measured road at the round; ``Box(0, 1)``.  Action: ``Discrete(2)``, 1 = join;
  held until the next round (the controller applies it every control interval).
* Reward: the round's measured reward (``sumo_measure``), shared by every agent in the step's
  dicts.  A vehicle that left the road during the round: ``terminated`` (its last
  observation); the rounds' end: every live agent ``truncated``.  A vehicle that entered:
  in the dicts from the round it is first seen (reward included), live from then on.
* Episodes: ``reset(seed)`` seeds the draw stream (``sumo_config.draw_episode``); ``reset()``
  takes the stream's next draw; ``options={"draw": Draw(...)}`` runs a given one.
* ``state()``: mean agent observation, agent share of the road, round / K (as the analytic
  env's ``global_state``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from platoonctl.core.observation import obs_dim
from platoonctl.envs.sumo_config import TRAIN_STREAM, Draw, SumoEnvConfig, draw_episode
from platoonctl.envs.sumo_episode import (
    Baseline,
    Decision,
    SumoEpisode,
    check_scenarios,
    reward_of,
)


class SumoParallelEnv(ParallelEnv):
    metadata = {"name": "platoonctl_sumo_v0", "render_modes": []}

    def __init__(self, cfg: SumoEnvConfig | None = None, seed: int | None = None,
                 work: str | Path | None = None, cache: str | Path | None = None) -> None:
        self.cfg = cfg or SumoEnvConfig()
        check_scenarios(self.cfg)  # the run's one-line errors, before any simulation
        self._tmp = None
        if work is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="platoonctl_env_")
            work = self._tmp.name
        self.episode = SumoEpisode(self.cfg, Path(work), Path(cache) if cache else None)
        dim = obs_dim(self.cfg.obs_version)
        self._obs_space = gym.spaces.Box(0.0, 1.0, shape=(dim,), dtype=np.float32)
        self._act_space = gym.spaces.Discrete(2)
        self.state_space = gym.spaces.Box(0.0, 1.0, shape=(dim + 2,), dtype=np.float32)
        self._rng = np.random.default_rng(np.random.SeedSequence([seed or 0, TRAIN_STREAM]))
        self.possible_agents: list[str] = []
        self.agents: list[str] = []
        self.draw: Draw | None = None
        self._base: Baseline | None = None
        self._last: Decision | None = None
        self._last_obs: dict[str, np.ndarray] = {}
        self._k = 0

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> gym.spaces.Discrete:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence([seed, TRAIN_STREAM]))
            self._act_space.seed(seed)
        draw = (options or {}).get("draw")
        self.draw = draw if isinstance(draw, Draw) else draw_episode(self._rng, self.cfg)
        self._base = self.episode.baseline(self.draw)
        d = self.episode.start(self.draw)
        self._k = 0
        self.possible_agents = list(self._base.agents)
        self._seen: set[str] = set()
        self._note_agents(d.agents)
        self.agents = list(d.agents)
        self._last = d
        obs = self._per_agent(d)
        self._last_obs = obs
        return dict(obs), {a: self._info(d, None) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if self._last is None or self._last.done:
            raise RuntimeError("step: the episode has ended (call reset)")
        before = list(self.agents)
        d = self.episode.step({a: int(v) for a, v in actions.items() if a in self._last_obs})
        self._k += 1
        assert self._base is not None
        r = reward_of(d, self._base, self._k, self.cfg)
        now = self._per_agent(d)
        if not d.done:
            self._note_agents(d.agents)
        # a vehicle first seen at the last round never acts: not an agent of this episode
        names = list(dict.fromkeys([*before, *([] if d.done else d.agents)]))
        obs = {a: now.get(a, self._last_obs.get(a)) for a in names}
        rew = dict.fromkeys(names, float(r["reward"]))
        term = {a: a not in now for a in names}
        trunc = {a: bool(d.done) and a in now for a in names}
        info = {a: self._info(d, r) for a in names}
        self.agents = [] if d.done else list(d.agents)
        if d.done:  # the episode's agents: exactly those that took part
            self.possible_agents = [a for a in self.possible_agents if a in self._seen]
        self._last, self._last_obs = d, {**self._last_obs, **now}
        return obs, rew, term, trunc, info

    def state(self) -> np.ndarray:
        d = self._last
        dim = self._obs_space.shape[0]
        if d is None or not len(d.obs):
            mean = np.zeros(dim, np.float32)
        else:
            mean = d.obs.mean(axis=0)
        share = len(d.agents) / max(d.n_vehicles, 1) if d is not None else 0.0
        return np.concatenate([mean, [share, self._k / self.cfg.rounds]]).astype(np.float32)

    def close(self) -> None:
        self.episode.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    # ------------------------------------------------------------------ helpers
    def _note_agents(self, agents: list[str]) -> None:
        self._seen.update(agents)
        known = set(self.possible_agents)
        self.possible_agents += [a for a in agents if a not in known]

    @staticmethod
    def _per_agent(d: Decision) -> dict[str, np.ndarray]:
        return {a: d.obs[i].copy() for i, a in enumerate(d.agents)}

    def _info(self, d: Decision, r: dict[str, float] | None) -> dict[str, Any]:
        out: dict[str, Any] = {"t": d.t, "round": self._k, "n_vehicles": d.n_vehicles}
        if r is not None:
            out |= r
        return out
