"""Gymnasium ids of the analytic training env (numpy, no SUMO, no torch).

Importing this module registers them (the ``gymnasium.envs`` entry point of the package names
``register_envs``; gymnasium >= 1.0 loads no entry points by itself, so import it, or give the
module in the id):

    import gymnasium as gym
    import platoonctl.envs
    env = gym.make("platoonctl/Platoon-v0", n_vehicles=100)      # one episode (PlatoonEnv)
    vec = gym.make_vec("platoonctl/Platoon-v0", num_envs=8, vectorization_mode="vector_entry_point")
    env = gym.make("platoonctl.envs:platoonctl/Platoon-v0")      # no import needed

Keyword arguments are ``platoonctl.train.env.EnvConfig`` fields (or ``cfg=EnvConfig(...)``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from platoonctl.train.env import EnvConfig
    from platoonctl.train.gym_env import PlatoonEnv, PlatoonVectorEnv

#: the registered ids
PLATOON_ID = "platoonctl/Platoon-v0"
ENV_IDS = (PLATOON_ID,)


def _config(cfg: EnvConfig | None = None, **kw: Any) -> EnvConfig:
    from platoonctl.train.env import EnvConfig

    if cfg is not None and kw:
        raise ValueError("env: give either cfg=EnvConfig(...) or EnvConfig fields, not both")
    return cfg if cfg is not None else EnvConfig(**kw)


def make_env(cfg: EnvConfig | None = None, **kw: Any) -> PlatoonEnv:
    """One episode of the batched env as a ``gymnasium.Env`` (``PlatoonEnv``)."""
    from platoonctl.train.gym_env import PlatoonEnv

    kw.pop("render_mode", None)  # no render modes; gymnasium passes None
    return PlatoonEnv(_config(cfg, **kw))


def make_vector_env(num_envs: int = 64, cfg: EnvConfig | None = None, seed: int | None = None,
                    **kw: Any) -> PlatoonVectorEnv:
    """``num_envs`` episodes in lock step (``PlatoonVectorEnv``, E = num_envs)."""
    from platoonctl.train.gym_env import PlatoonVectorEnv

    kw.pop("render_mode", None)
    return PlatoonVectorEnv(_config(cfg, **kw).with_(n_episodes=int(num_envs)), seed)


def register_envs() -> None:
    """Register ``ENV_IDS`` with gymnasium (again: a no-op)."""
    import gymnasium as gym

    if PLATOON_ID not in gym.registry:
        gym.register(id=PLATOON_ID, entry_point="platoonctl.envs:make_env",
                     vector_entry_point="platoonctl.envs:make_vector_env")


register_envs()
