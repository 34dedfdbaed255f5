"""The analytic training env and its Gymnasium / PettingZoo faces."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from platoonctl.core import MetricConfig, TopologyConfig, build_topology, sequence_metrics
from platoonctl.core.observation import build_observations
from platoonctl.train.env import EnvConfig, TopoVecEnv


def small(**kw):
    return EnvConfig(**{"n_episodes": 3, "n_vehicles": 40, "rounds": 3, **kw})


def test_round0_sees_no_platoons_and_all_ones_gives_zero_reward():
    env = TopoVecEnv(small(), seed=1)
    obs, _ = env.reset()
    assert obs.shape == (3, 40, 11) and obs.dtype == np.float32
    assert np.all(obs[:, :, [1, 4, 6, 8, 10]] == 0)  # every Z is 0: no platoons
    _, r, term, trunc, info = env.step(np.ones((3, 40), np.int8))
    np.testing.assert_allclose(r, 0.0, atol=1e-12)  # PS2 is the baseline
    np.testing.assert_allclose(info["capacity"], info["capacity_base"])
    assert not term.any() and not trunc.any()


def test_step_matches_core_on_given_actions():
    cfg = small(v_e=21.0)
    env = TopoVecEnv(cfg, seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    a = rng.integers(0, 2, size=(3, 40))
    obs, r, _, _, info = env.step(a)
    topo = build_topology(env.types, a * env.agent_mask, TopologyConfig(), v_e=21.0)
    m = sequence_metrics(topo, MetricConfig(21.0))
    np.testing.assert_allclose(info["capacity"], m.capacity)
    np.testing.assert_allclose(info["gh"], m.gh)
    np.testing.assert_array_equal(info["max_size"], m.max_size)
    np.testing.assert_array_equal(obs, build_observations(env.types, topo.z, topo.headway_s))
    # H rows of the action are ignored
    a2 = a.copy()
    a2[~env.agent_mask] = 1 - a2[~env.agent_mask]
    env.reset(seed=2)
    _, r2, _, _, _ = env.step(a2)
    np.testing.assert_array_equal(r, r2)


def test_terminates_after_k_rounds_and_refuses_more():
    env = TopoVecEnv(small(), seed=0)
    env.reset()
    for k in range(3):
        _, _, term, _, _ = env.step(np.zeros((3, 40)))
        assert term.all() == (k == 2)
    with pytest.raises(RuntimeError):
        env.step(np.zeros((3, 40)))


def test_random_penetration_mode_varies_composition():
    env = TopoVecEnv(small(n_episodes=50, random_penetration=True), seed=0)
    env.reset()
    share = env.agent_mask.mean(axis=1)
    assert share.std() > 0.1  # P_C = 2 P_CAV ~ U[0, 1]


def rollout(seed: int, policy_seed: int):
    env = TopoVecEnv(small(rounds=4), seed=seed)
    rng = np.random.default_rng(policy_seed)
    obs, _ = env.reset()
    out = [obs.copy()]
    for _ in range(4):
        obs, r, _, _, info = env.step(rng.integers(0, 2, size=obs.shape[:2]))
        out += [obs.copy(), r.copy(), info["gh"].copy()]
    return out


def test_same_seed_same_multistep_rollout_and_other_seed_differs():
    a, b, c = rollout(7, 3), rollout(7, 3), rollout(8, 3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="rounds"):
        EnvConfig(rounds=0)
    with pytest.raises(ValueError, match="scheme"):
        EnvConfig(topology=TopologyConfig(scheme="ps1"))
    with pytest.raises(ValueError, match="v_ref"):
        EnvConfig(v_e=-1.0)


def test_gymnasium_check_env_single_episode_view():
    from gymnasium.utils.env_checker import check_env

    from platoonctl.train.gym_env import PlatoonEnv

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(PlatoonEnv(small(n_vehicles=30)), skip_render_check=True)


def test_gymnasium_vector_env_autoresets():
    from platoonctl.train.gym_env import PlatoonVectorEnv

    venv = PlatoonVectorEnv(small(rounds=2), seed=0)
    obs, info = venv.reset(seed=5)
    assert venv.observation_space.contains(obs)
    first = obs.copy()
    for _ in range(2):
        obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert term.all()
    obs, r, term, _, _ = venv.step(venv.action_space.sample())  # the autoreset step
    assert not term.any() and np.all(r == 0)
    assert not np.array_equal(obs, first)  # new sequences


def test_pettingzoo_parallel_api_and_seeded_state():
    from pettingzoo.test import parallel_api_test

    from platoonctl.train.pz_env import PlatoonParallelEnv

    env = PlatoonParallelEnv(small(n_vehicles=30), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=10)
    obs, _ = env.reset(seed=3)
    names = set(env.agents)
    assert env.state().shape == env.state_space.shape
    assert env.state_space.contains(env.state())
    obs2, _ = env.reset(seed=3)
    assert names.isdisjoint(env.agents)  # names are never reused
    np.testing.assert_array_equal(np.stack(list(obs.values())), np.stack(list(obs2.values())))
