"""Fault model: validation, no draws without faults, bit-for-bit fault-free equivalence,
loss 1, reproducibility, Gilbert-Elliott statistics, latency (analytic side, no SUMO)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from platoonctl.core.faults import FaultConfig, FaultProcess, faulted_topology, observable_mask
from platoonctl.core.sampling import Penetration, sample_types
from platoonctl.core.topology import TopologyConfig, build_topology
from platoonctl.train.env import EnvConfig, TopoVecEnv


@pytest.mark.parametrize(("kw", "field"), [
    ({"v2v_loss": 1.5}, "v2v_loss"),
    ({"v2v_loss": -0.1}, "v2v_loss"),
    ({"v2v_loss": float("nan")}, "v2v_loss"),
    ({"p_good_to_bad": 2.0}, "p_good_to_bad"),
    ({"p_good_to_bad": 0.1, "p_bad_to_good": 0.0}, "p_bad_to_good"),
    ({"loss_bad": -1}, "loss_bad"),
    ({"v2v_latency": -1}, "v2v_latency"),
    ({"v2v_latency": 1.5}, "v2v_latency"),
    ({"sensor_dropout": 3}, "sensor_dropout"),
    ({"obs_noise_m": -1.0}, "obs_noise_m"),
    ({"obs_noise_mps": float("inf")}, "obs_noise_mps"),
    ({"seed": -3}, "seed"),
])
def test_bad_values_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        FaultConfig(**kw)


def test_default_is_ideal_and_draws_nothing():
    fc = FaultConfig()
    assert not fc.enabled and fc.mean_loss == 0.0
    assert not FaultConfig(v2v_loss=0.0, p_good_to_bad=0.3, loss_bad=0.0).enabled
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    d = FaultProcess(fc, rng).draw((4, 50))
    assert d.link_ok is None and d.sensor_ok is None and d.spacing_err_m is None
    assert rng.bit_generator.state == before  # not a single random number


def _types(E=16, N=300, seed=0):
    return sample_types(np.random.default_rng(seed), E, N, Penetration(0.3, 0.3, 0.2, 0.2))


@pytest.mark.parametrize("scheme", ["ps1", "ps2"])
def test_all_observable_equals_fault_free(scheme):
    t = _types()
    cfg = TopologyConfig(scheme=scheme, l_max=8)
    a = build_topology(t, None, cfg)
    b = build_topology(t, None, cfg, observable=np.ones(t.shape, bool))
    c = build_topology(t, None, cfg, observable=observable_mask(t, None, None))
    for f in ("platoon_id", "z", "size", "pattern", "headway_s", "joined"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        np.testing.assert_array_equal(getattr(a, f), getattr(c, f))


def _rollout(fc, seed=7, rounds=4):
    env = TopoVecEnv(EnvConfig(n_episodes=6, n_vehicles=200, rounds=rounds, faults=fc),
                     seed=seed)
    obs, _ = env.reset()
    out = [env.types.copy(), obs.copy()]
    rng = np.random.default_rng(1)  # a fixed random policy
    for _ in range(rounds):
        act = (rng.random(env.types.shape) < 0.7).astype(np.int8)
        obs, r, _d, _t, info = env.step(act)
        out += [obs.copy(), r.copy(), *(np.asarray(v).copy() for v in info.values())]
    return out


def _same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_env_loss_zero_is_bit_for_bit_fault_free():
    ref = _rollout(None)
    assert _same(ref, _rollout(FaultConfig()))
    assert _same(ref, _rollout(FaultConfig(v2v_loss=0.0, sensor_dropout=0.0)))
    # the fault path itself (draws, masks, noisy distances) with no effective fault: a
    # distance error of 1 nm cannot change a 300 m range decision
    assert _same(ref, _rollout(FaultConfig(obs_noise_m=1e-9)))


def test_env_faults_change_results_but_not_the_sequences():
    ref = _rollout(None)
    got = _rollout(FaultConfig(v2v_loss=0.3))
    np.testing.assert_array_equal(ref[0], got[0])  # same vehicle types drawn
    assert not _same(ref, got)


@pytest.mark.parametrize("fc", [
    FaultConfig(v2v_loss=1.0),
    FaultConfig(v2v_loss=1.0, p_good_to_bad=0.3, p_bad_to_good=0.5, loss_bad=1.0),
], ids=["bernoulli", "burst"])
def test_loss_one_no_platoon_survives(fc):
    env = TopoVecEnv(EnvConfig(n_episodes=4, n_vehicles=300, rounds=3, faults=fc), seed=2)
    obs, _ = env.reset()
    for _ in range(3):
        obs, _r, _d, _t, info = env.step(np.ones(env.types.shape, np.int8))
        assert (info["n_platoons"] == 0).all() and (info["max_size"] == 0).all()
        assert (obs[:, :, 1] == 0).all()  # Z_i: nobody in a platoon


def test_loss_one_topology_for_ps1_and_ps2():
    t = _types()
    d = FaultProcess(FaultConfig(v2v_loss=1.0)).draw(t.shape)
    for scheme in ("ps1", "ps2"):
        topo = faulted_topology(t, None, TopologyConfig(scheme=scheme), d)
        assert (topo.z == 0).all() and not topo.joined.any()


def test_seeded_faults_reproducible():
    fc = FaultConfig(v2v_loss=0.2, p_good_to_bad=0.1, p_bad_to_good=0.4, sensor_dropout=0.1,
                     obs_noise_m=2.0, v2v_latency=1)
    assert _same(_rollout(fc, seed=5), _rollout(fc, seed=5))
    assert not _same(_rollout(fc, seed=5), _rollout(fc, seed=6))
    a = FaultProcess(fc).draw((3, 40))
    b = FaultProcess(fc).draw((3, 40))
    c = FaultProcess(FaultConfig(**{**fc.to_dict(), "seed": 1})).draw((3, 40))
    np.testing.assert_array_equal(a.link_ok, b.link_ok)
    np.testing.assert_array_equal(a.sensor_ok, b.sensor_ok)
    assert not np.array_equal(a.link_ok, c.link_ok)


def test_gilbert_elliott_rate_and_bursts():
    fc = FaultConfig(p_good_to_bad=0.05, p_bad_to_good=0.25, loss_bad=1.0)
    proc = FaultProcess(fc)
    ok = np.stack([proc.draw((1, 4000)).link_ok[0] for _ in range(200)])  # (time, links)
    lost = ~ok
    assert abs(lost.mean() - fc.mean_loss) < 0.01  # 1/6 stationary
    # mean burst length 1 / p_bad_to_good = 4 intervals (vs 1.2 for Bernoulli at 1/6)
    starts = lost[1:] & ~lost[:-1]
    runs = lost[1:].sum() / max(starts.sum(), 1)
    assert 3.5 < runs < 4.5


def test_latency_delays_the_neighbour_fields():
    proc = FaultProcess(FaultConfig(v2v_latency=2))
    seen = []
    for k in range(5):
        obs = np.full((1, 3, 11), float(k), np.float32)
        seen.append(proc.observe(obs))
    assert [float(s[0, 0, 0]) for s in seen] == [0, 1, 2, 3, 4]  # own fields: now
    assert [float(s[0, 0, 5]) for s in seen] == [0, 0, 0, 1, 2]  # neighbours: 2 intervals old


def test_train_cli_passes_faults_to_the_env(tmp_path, monkeypatch):
    ppo = pytest.importorskip("platoonctl.train.ppo")
    from platoonctl.cli import main

    seen = {}

    def fake_train(args):
        seen["args"] = args
        (Path(args.out) / "policy.safetensors").write_bytes(b"")
        return Path(args.out)

    monkeypatch.setattr(ppo, "train", fake_train)
    rc = main(["train", "--out", str(tmp_path / "a"), "--no-progress", "--v2v-loss", "0.4",
               "--sensor-dropout", "0.1"])
    assert rc == 0
    env_cfg = seen["args"].env_config()
    assert env_cfg.faults == FaultConfig(v2v_loss=0.4, sensor_dropout=0.1)
    assert main(["train", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert seen["args"].env_config().faults is None  # no fault options: the ideal env


def test_gilbert_elliott_starts_stationary():
    fc = FaultConfig(p_good_to_bad=0.02, p_bad_to_good=0.08, loss_bad=1.0)  # pi_bad = 0.2
    first = ~FaultProcess(fc).draw((1, 20000)).link_ok
    assert abs(first.mean() - 0.2) < 0.015  # the nominal rate from the first interval on
