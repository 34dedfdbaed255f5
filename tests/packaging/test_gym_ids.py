"""The gymnasium ids of the package: registered through its ``gymnasium.envs`` entry point,
made by id, checked by gymnasium's full env checker (render check included)."""

from __future__ import annotations

import warnings
from importlib import metadata

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

from platoonctl.train.env import EnvConfig


def test_entry_point_registers_the_ids() -> None:
    (ep,) = [e for e in metadata.entry_points(group="gymnasium.envs") if e.name == "platoonctl"]
    assert ep.value == "platoonctl.envs:register_envs"
    ep.load()()  # what a plugin loader does; again is a no-op
    ep.load()()
    from platoonctl.envs import ENV_IDS

    assert set(ENV_IDS) <= set(gym.registry)


def test_make_by_id_passes_the_full_env_checker() -> None:
    import platoonctl.envs  # noqa: F401  (registers)

    env = gym.make("platoonctl/Platoon-v0", n_vehicles=30)
    assert env.spec is not None and env.spec.id == "platoonctl/Platoon-v0"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # no skip_render_check: the spec is there
    obs, info = env.reset(seed=3)
    assert obs.shape == (30, 11) and info["action_mask"].shape == (30,)
    again, _ = gym.make("platoonctl/Platoon-v0", cfg=EnvConfig(n_vehicles=30)).reset(seed=3)
    np.testing.assert_array_equal(obs, again)


def test_module_form_and_vector_entry_point() -> None:
    env = gym.make("platoonctl.envs:platoonctl/Platoon-v0", n_vehicles=12, obs_version=2)
    assert env.observation_space.shape == (12, 16)
    vec = gym.make_vec("platoonctl/Platoon-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       n_vehicles=12)
    assert vec.num_envs == 3
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 12, 11)
