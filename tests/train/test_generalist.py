"""Issue 11: observation version 2, the training distribution, counterfactual credit, the v2
policy files and the evaluate command's contexts and seed streams."""

from __future__ import annotations

import json

import numpy as np
import pytest

from platoonctl.cli import main
from platoonctl.core import Penetration, sample_types
from platoonctl.core.analytic_metrics import stability_scale
from platoonctl.core.models import ModelParams
from platoonctl.core.observation import (
    OBS_DIM,
    build_observations,
    encode_ve,
    obs_context,
    obs_dim,
)
from platoonctl.core.speeds import VeSpec
from platoonctl.core.topology import TopologyConfig, build_topology
from platoonctl.errors import PolicyError
from platoonctl.policy.drl import load_policy, save_policy
from platoonctl.train import ppo
from platoonctl.train.credit import Objective, flip_model, flip_values
from platoonctl.train.distribution import TrainDistribution, check_mix, parse_mix
from platoonctl.train.env import (
    EnvConfig,
    TopoVecEnv,
    analytic_range_spacing,
    row_metrics,
    terms_rows,
    topology_metrics,
)


def _seq(seed=0, e=3, n=80):
    return sample_types(np.random.default_rng(seed), e, n, Penetration())


# ------------------------------------------------------------------ observation version 2
def test_v2_extends_v1_and_mix_is_the_share_within_range():
    t = _seq()
    topo = build_topology(t, None)
    v = np.array([20.0, 20.87, 21.5])
    o2 = build_observations(t, topo.z, topo.headway_s, version=2, v_e=v, comm_range_m=120.0)
    o1 = build_observations(t, topo.z, topo.headway_s)
    assert o2.shape == (3, 80, obs_dim(2)) and obs_dim(2) == 16 and o2.dtype == np.float32
    np.testing.assert_array_equal(o2[..., :OBS_DIM], o1)
    np.testing.assert_allclose(o2[:, 0, OBS_DIM], encode_ve(v))
    assert 0.0 <= o2.min() and o2.max() <= 1.0
    for e in range(3):  # brute force: distance = sum of v T + s0 + L of the patterns between
        sp = v[e] * topo.headway_s[e] + 7.0
        sp[0] = 0.0
        x = np.cumsum(sp)
        for i in (0, 17, 79):
            near = np.abs(x - x[i]) < 120.0
            want = np.bincount(t[e][near], minlength=4) / near.sum()
            np.testing.assert_allclose(o2[e, i, OBS_DIM + 1:], want, atol=1e-6)


def test_v2_measured_spacing_and_one_row():
    t = _seq(1)[0]
    topo = build_topology(t, None)
    sp = np.full(len(t), 30.0)
    o = build_observations(t, topo.z, topo.headway_s, version=2, v_e=20.0, spacing_m=sp,
                           comm_range_m=95.0)
    # 30 m spacing, range 95 m: 3 ahead + 3 behind + itself in the middle of the road
    i = 40
    want = np.bincount(t[i - 3:i + 4], minlength=4) / 7
    np.testing.assert_allclose(o[i, OBS_DIM + 1:], want, atol=1e-6)


def test_v2_needs_v_ref_and_versions_are_checked():
    t = _seq()
    topo = build_topology(t, None)
    with pytest.raises(ValueError, match="v_ref"):
        build_observations(t, topo.z, topo.headway_s, version=2)
    with pytest.raises(ValueError, match="obs_version"):
        build_observations(t, topo.z, topo.headway_s, version=3)

    class P:
        obs_version = 2

    assert obs_context(object(), None) == {}
    assert obs_context(P(), 20.5)["v_e"] == 20.5
    with pytest.raises(ValueError, match="v_ref"):
        obs_context(P(), None)


# ------------------------------------------------------------------ distribution and env
def test_distribution_draws_and_bad_input():
    d = TrainDistribution()
    sh, v = d.draw(np.random.default_rng(0), 500)
    assert sh.shape == (500, 4) and np.allclose(sh.sum(axis=1), 1) and (sh >= 0).all()
    assert v.min() >= 20.0 and v.max() <= 21.5 and len(np.unique(v)) <= 31
    fam = np.isclose(sh[:, 0], sh[:, 1]) & np.isclose(sh[:, 2], sh[:, 3])
    assert 0.5 < fam.mean() < 0.9 and sh[fam, 0].min() >= 0.05 and sh[fam, 0].max() <= 0.45
    with pytest.raises(ValueError, match="empty or invalid v_e range"):
        TrainDistribution(ve=VeSpec(21.0, 20.0))
    with pytest.raises(ValueError, match="HV=-0.1"):
        check_mix((0.5, 0.3, 0.3, -0.1))
    with pytest.raises(ValueError, match="CHV=nan"):
        parse_mix("0.5,nan,0.3,0.2")
    with pytest.raises(ValueError, match="sum to 1.1"):
        parse_mix("0.4,0.3,0.2,0.2")


def test_env_per_episode_v_e_matches_the_scalar_model():
    cfg = EnvConfig(n_episodes=4, n_vehicles=60, rounds=2, obs_version=2,
                    distribution=TrainDistribution())
    env = TopoVecEnv(cfg, seed=3)
    obs, _ = env.reset()
    assert obs.shape == (4, 60, 16) and len(env.v_e) == 4
    a = (np.random.default_rng(0).random((4, 60)) < 0.6).astype(np.int8)
    _, r, _, _, info = env.step(a)
    from platoonctl.core.analytic_metrics import MetricConfig

    for e in range(4):  # each episode = the scalar-v_e model at its own v_e
        base = topology_metrics(build_topology(env.types[e:e + 1], None, v_e=env.v_e[e]),
                                MetricConfig(env.v_e[e]))
        m = topology_metrics(build_topology(env.types[e:e + 1], a[e:e + 1] * env.agent_mask[e],
                                            v_e=env.v_e[e]), MetricConfig(env.v_e[e]))
        np.testing.assert_allclose(info["capacity"][e], m.capacity[0])
        np.testing.assert_allclose(info["capacity_base"][e], base.capacity[0])
        np.testing.assert_allclose(info["gh"][e], m.gh[0])
    env2 = TopoVecEnv(cfg, seed=3)
    np.testing.assert_array_equal(env2.reset()[0], TopoVecEnv(cfg, seed=3).reset()[0])


# ------------------------------------------------------------------ counterfactual credit
@pytest.mark.parametrize("hinge", [0.0, 7.0])
def test_flip_values_are_exact_without_l_max(hinge):
    rng = np.random.default_rng(1)
    t = sample_types(rng, 3, 40, Penetration())
    v = np.array([20.0, 20.87, 21.5])
    P = ModelParams()
    sp = analytic_range_spacing(t, v, P)
    a = (rng.random(t.shape) < 0.5).astype(np.int8)
    cfg = TopologyConfig()
    base = row_metrics(build_topology(t, None, cfg, spacing_m=sp), v, P)
    obj = Objective(margin=0.01, hinge_weight=hinge)
    topo = build_topology(t, a, cfg, spacing_m=sp)
    now, flip = flip_values(flip_model(t, v, cfg, P, sp), topo, base.capacity, base.gh, obj)
    for e in range(3):
        for i in np.flatnonzero(t[e] <= 1):
            a2 = a.copy()
            a2[e, i] = 1 - a2[e, i]
            m2 = row_metrics(build_topology(t, a2, cfg, spacing_m=sp), v, P)
            scale = stability_scale(base.gh, terms_rows(v, P), calibrated=False)
            want = obj.value(m2.capacity, m2.gh, base.capacity, base.gh, scale)[e]
            assert abs(flip[e, i] - want) < 1e-9


def test_difference_training_is_seeded_and_learns_something(tmp_path):
    kw = dict(iterations=3, n_vehicles=60, episodes_per_iter=4, rounds=2, mix="general",
              v_e_range=(20.5, 21.5), obs_version=2, credit="difference", progress=False,
              plot=False, val_every=1, val_episodes=4, threads=1, bc_warmstart=1,
              bc_sequences=6, bc_steps=20, bc_margin=0.005, temperature=0.5)
    a = ppo.train(ppo.Args(out=str(tmp_path / "a"), **kw))
    b = ppo.train(ppo.Args(out=str(tmp_path / "b"), **kw))
    assert (a / "policy.safetensors").read_bytes() == (b / "policy.safetensors").read_bytes()
    pol = load_policy(a / "policy")
    assert pol.obs_version == 2 and pol.obs_dim == 16
    side = json.loads((a / "policy.json").read_text())
    assert side["training"]["iterations"] == 3 and side["training"]["bc"]["rounds"] == 1
    assert side["obs_fields"][-5:] == ["v_e", "mix_CAV", "mix_CHV", "mix_AV", "mix_HV"]
    with pytest.raises(ValueError, match="credit"):
        ppo.Args(credit="magic")


# ------------------------------------------------------------------ policy files
def _v2_policy(tmp_path, bias=5.0, name="v2"):
    w = [np.zeros((1, 16), np.float32)]
    b = [np.full(1, bias, np.float32)]
    save_policy(tmp_path / name, w, b, {"training_args": {"rounds": 2}})
    return tmp_path / name


def test_v2_file_round_trip_and_mismatched_observation(tmp_path):
    pol = load_policy(_v2_policy(tmp_path))
    assert pol.obs_version == 2
    assert pol.act(np.zeros((3, 16), np.float32)).tolist() == [1, 1, 1]
    with pytest.raises(PolicyError, match="context fields"):
        pol.act(np.zeros((3, 11), np.float32))
    side = json.loads((tmp_path / "v2.json").read_text())
    side["obs_fields"] = side["obs_fields"][:-1] + ["something_else"]
    (tmp_path / "v2.json").write_text(json.dumps(side))
    with pytest.raises(PolicyError, match="context fields"):
        load_policy(tmp_path / "v2")


def test_evaluate_bad_inputs_exit_2(tmp_path, capsys):
    p = _v2_policy(tmp_path)
    for extra, word in ((["--mix", "0.5,0.5,0.2,-0.2"], "HV=-0.2"),
                        (["--mix", "0.4,0.3,0.2,0.2"], "sum to"),
                        (["--mix", "nan,0.3,0.2,0.2"], "CAV=nan")):
        assert main(["evaluate", "--policy", str(p), "--seeds", "2", "--n", "30", *extra]) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1
    assert main(["train", "--out", str(tmp_path / "t"), "--v-ref-range", "21", "20"]) == 2
    assert "empty or invalid v_e range" in capsys.readouterr().err
    side = json.loads((tmp_path / "v2.json").read_text())
    side["obs_version"] = 7
    (tmp_path / "v2.json").write_text(json.dumps(side))
    assert main(["evaluate", "--policy", str(p), "--seeds", "2", "--n", "30"]) == 2
    assert "observation version 7" in capsys.readouterr().err


def test_evaluate_mix_sweep_streams_and_selection(tmp_path, capsys):
    join = _v2_policy(tmp_path, 5.0, "join")  # = PS2
    leave = _v2_policy(tmp_path, -5.0, "leave")  # = no platoons: heavily penalised
    out = tmp_path / "ev"
    rc = main(["evaluate", "--policy", str(leave), str(join), "--mix-sweep", "--sweep-per-p", "1",
               "--sweep-dirichlet", "4", "--v-ref", "20.87", "--n", "40", "--seed", "5",
               "--selection-seed", "9", "--no-oracle", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "reporting stream seed 5" in text and "selection stream seed 9" in text
    doc = json.loads((out / "evaluation.json").read_text())
    assert doc["streams"]["reporting"]["seed"] == 5
    assert doc["streams"]["selection"]["seed"] == 9
    assert doc["streams"]["selection"]["chosen"] == str(join)
    cells = [r for r in doc["groups"]["cell"] if r["method"] == "drl"]
    assert len(cells) >= 9 and all(r["reward"] == 0.0 for r in cells)
    rc = main(["evaluate", "--policy", str(join), "--mix", "0.4,0.2,0.2,0.2", "--seeds", "2",
               "--n", "30", "--v-ref", "20", "21", "--tune-threshold", "--selection-seeds", "2",
               "--no-oracle", "--out", str(tmp_path / "ev2")])
    assert rc == 0
    doc = json.loads((tmp_path / "ev2" / "evaluation.json").read_text())
    assert doc["streams"]["selection"]["used"] and doc["config"]["mix"] == ["0.4,0.2,0.2,0.2"]


def test_sumo_decide_builds_the_v2_observation_from_measured_spacing(tmp_path):
    from platoonctl.sumo.controller import decide

    class Recorder:
        name, scheme, obs_version = "rec", "ps2", 2
        seen: list = []

        def act(self, obs):
            self.seen.append(obs)
            return np.ones(len(obs), dtype=np.int8)

    t = _seq(4)[0]
    prev = build_topology(t, np.zeros(len(t), np.int8))
    sp = np.full(len(t), 25.0)
    rec = Recorder()
    topo = decide(t, prev, rec, TopologyConfig(), sp, v_e=20.87)
    want = build_observations(t, prev.z, prev.headway_s, version=2, v_e=20.87, spacing_m=sp)
    np.testing.assert_array_equal(rec.seen[0], want[t <= 1])
    assert topo.joined.any()
    with pytest.raises(ValueError, match="v_ref"):
        decide(t, prev, rec, TopologyConfig(), sp)


def test_per_ve_threshold_table_is_used_and_checked(tmp_path):
    w = [np.zeros((1, 16), np.float32)]
    b = [np.zeros(1, np.float32)]  # logit 0 everywhere
    table = {"v_e": [20.0, 21.0], "logit": [-1.0, 1.0]}
    save_policy(tmp_path / "t", w, b, {"join_threshold_by_ve": table})
    pol = load_policy(tmp_path / "t")
    obs = np.zeros((3, 16), np.float32)
    obs[:, OBS_DIM] = encode_ve(np.array([20.0, 20.4, 21.0]))
    # logit 0 > threshold -1 (20.0) and -0.2 (20.4): join; not > +1 at 21.0
    assert pol.act(obs).tolist() == [1, 1, 0]
    side = json.loads((tmp_path / "t.json").read_text())
    side["join_threshold_by_ve"] = {"v_e": [21.0, 20.0], "logit": [0.0, 0.0]}
    (tmp_path / "t.json").write_text(json.dumps(side))
    with pytest.raises(PolicyError, match="join_threshold_by_ve"):
        load_policy(tmp_path / "t")


def test_evaluate_a_mix_without_connected_vehicles(tmp_path, capsys):
    # no C vehicles: PS2 has no platoons; the % columns must not divide by zero
    p = _v2_policy(tmp_path)
    assert main(["evaluate", "--policy", str(p), "--mix", "0,0,0.5,0.5", "--seeds", "2",
                 "--n", "30", "--no-oracle"]) == 0
    assert "n/a" in capsys.readouterr().out


def test_gym_and_pettingzoo_faces_with_observation_version_2():
    import warnings

    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    from platoonctl.train.gym_env import PlatoonEnv
    from platoonctl.train.pz_env import PlatoonParallelEnv

    cfg = EnvConfig(n_episodes=2, n_vehicles=30, rounds=2, obs_version=2,
                    distribution=TrainDistribution())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(PlatoonEnv(cfg), skip_render_check=True)
        env = PlatoonParallelEnv(cfg, seed=0)
        parallel_api_test(env, num_cycles=4)
    env.reset(seed=1)
    assert env.state().shape == env.state_space.shape == (18,)


def test_train_cli_ippo_keeps_the_paper_context(tmp_path):
    # IPPO's Args inherit PPO's distribution fields; the CLI's generalist defaults must not
    # reach it (its actor is the 11-field version-1 one)
    out = tmp_path / "ippo"
    assert main(["train", "--algo", "ippo", "--out", str(out), "--iterations", "1", "--n", "30",
                 "--episodes-per-iter", "2", "--rounds", "1", "--threads", "1", "--val-episodes",
                 "2", "--no-progress"]) == 0
    side = json.loads((out / "policy.json").read_text())
    assert side["obs_version"] == 1 and side["training_args"]["mix"] == "fixed"
