"""The training environments: the analytic one (numpy, no SUMO, no torch) and the SUMO one.

Analytic: ``platoonctl.train.env`` (batched), its Gymnasium and PettingZoo faces.  SUMO
(libsumo, docs/envs.md): ``SumoParallelEnv`` (PettingZoo, one agent per connected vehicle),
``SumoEgoEnv`` (Gymnasium, one ego vehicle; ``platoonctl/Sumo-v0``), ``SumoVecEnv`` (N
subprocess workers, the trainer's), configured by ``SumoEnvConfig``.

Importing this module registers them (the ``gymnasium.envs`` entry point of the package names
``register_envs``; gymnasium >= 1.0 loads no entry points by itself, so import it, or give the
module in the id):

    import gymnasium as gym
    import platoonctl.envs
    env = gym.make("platoonctl/Platoon-v0", n_vehicles=100)      # one episode (PlatoonEnv)
    vec = gym.make_vec("platoonctl/Platoon-v0", num_envs=8, vectorization_mode="vector_entry_point")
    env = gym.make("platoonctl.envs:platoonctl/Platoon-v0")      # no import needed

Keyword arguments are ``platoonctl.train.env.EnvConfig`` fields (or ``cfg=EnvConfig(...)``);
for ``platoonctl/Sumo-v0`` ``platoonctl.envs.sumo_config.SumoEnvConfig`` fields.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from platoonctl.train.env import EnvConfig
    from platoonctl.train.gym_env import PlatoonEnv, PlatoonVectorEnv

#: the registered ids
PLATOON_ID = "platoonctl/Platoon-v0"
SUMO_ID = "platoonctl/Sumo-v0"
ENV_IDS = (PLATOON_ID, SUMO_ID)

__all__ = ["ENV_IDS", "PLATOON_ID", "SUMO_ID", "make_env", "make_sumo_env", "make_vector_env",
           "register_envs", "SumoEnvConfig", "SumoParallelEnv", "SumoEgoEnv", "SumoVecEnv"]


def __getattr__(name: str) -> Any:
    """The SUMO classes, imported on first use (libsumo and pettingzoo load only then)."""
    where = {"SumoEnvConfig": "sumo_config", "Draw": "sumo_config",
             "SumoParallelEnv": "sumo_parallel", "SumoEgoEnv": "sumo_gym",
             "SumoVecEnv": "workers"}
    if name in where:
        import importlib

        return getattr(importlib.import_module(f"platoonctl.envs.{where[name]}"), name)
    raise AttributeError(f"module 'platoonctl.envs' has no attribute {name!r}")


def make_sumo_env(cfg: Any = None, work: str | None = None, cache: str | None = None,
                  **kw: Any) -> Any:
    """One SUMO episode's ego view (``SumoEgoEnv``); ``kw``: ``SumoEnvConfig`` fields."""
    from platoonctl.envs.sumo_config import SumoEnvConfig
    from platoonctl.envs.sumo_gym import SumoEgoEnv

    kw.pop("render_mode", None)
    if cfg is not None and kw:
        raise ValueError("env: give either cfg=SumoEnvConfig(...) or its fields, not both")
    return SumoEgoEnv(cfg if cfg is not None else SumoEnvConfig(**kw), work=work, cache=cache)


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
    if SUMO_ID not in gym.registry:
        gym.register(id=SUMO_ID, entry_point="platoonctl.envs:make_sumo_env")


register_envs()
