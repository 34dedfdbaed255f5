"""PPO-CTDE trainer: GAE, determinism, resume, Ctrl-C, a learning smoke test."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from platoonctl.train import ppo  # noqa: E402
from platoonctl.train.common import load_checkpoint  # noqa: E402


def tiny(tmp_path, name, **kw):
    base = dict(out=str(tmp_path / name), n_vehicles=40, episodes_per_iter=4, rounds=2,
                iterations=4, checkpoint_every=2, progress=False, threads=1, hidden=8,
                critic_hidden=8, update_epochs=2, minibatches=2, plot=False, val_every=2,
                val_episodes=3)
    return ppo.Args(**{**base, **kw})


def test_gae_matches_reference_loop():
    rng = np.random.default_rng(0)
    T, E, g, lam = 5, 3, 0.9, 0.8
    r, v, last = rng.normal(size=(T, E)), rng.normal(size=(T, E)), rng.normal(size=E)
    d = np.zeros((T, E))
    d[2, 1] = 1.0  # an episode boundary inside the batch
    d[T - 1] = 1.0
    adv, ret = ppo.gae(r, v, d, last, g, lam)
    ref = np.zeros((T, E))
    for e in range(E):
        for t in range(T):
            a, w = 0.0, 1.0
            for u in range(t, T):
                nxt = last[e] if u == T - 1 else v[u + 1, e]
                delta = r[u, e] + g * nxt * (1 - d[u, e]) - v[u, e]
                a += w * delta
                if d[u, e]:
                    break
                w *= g * lam
            ref[t, e] = a
    np.testing.assert_allclose(adv, ref, rtol=1e-12)
    np.testing.assert_allclose(ret, ref + v)


def rows(out):
    with (out / "progress.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_same_seed_same_result_other_seed_differs(tmp_path):
    a = ppo.train(tiny(tmp_path, "a", plot=True))
    b = ppo.train(tiny(tmp_path, "b"))
    c = ppo.train(tiny(tmp_path, "c", seed=2, iterations=4))
    assert (a / "policy.safetensors").read_bytes() == (b / "policy.safetensors").read_bytes()
    assert rows(a) == rows(b) and len(rows(a)) == 4
    assert (a / "policy.safetensors").read_bytes() != (c / "policy.safetensors").read_bytes()
    assert (a / "curves.png").stat().st_size > 1000
    side = (a / "policy.json").read_text()
    assert '"selected_iteration"' in side and (a / "policy_last.safetensors").exists()
    vals = [r["val_reward"] for r in rows(a)]
    assert vals[0] == "" and vals[1] != ""  # validated every val_every = 2 iterations


def test_resume_is_bit_for_bit(tmp_path):
    full = ppo.train(tiny(tmp_path, "full"))
    part = ppo.train(tiny(tmp_path, "part", iterations=2))
    assert load_checkpoint(part / "checkpoint.pt")["iteration"] == 2
    resumed = ppo.train(tiny(tmp_path, "part", resume=True))
    assert (full / "policy.safetensors").read_bytes() == (resumed / "policy.safetensors").read_bytes()
    assert rows(full) == rows(resumed)
    with pytest.raises(ValueError, match="lr"):
        ppo.train(tiny(tmp_path, "part", resume=True, lr=1e-2, iterations=6))


def test_ctrl_c_writes_checkpoint_of_last_completed_iteration(tmp_path, monkeypatch):
    args = tiny(tmp_path, "int", iterations=6, checkpoint_every=100)
    real, calls = ppo.iteration, {"n": 0}

    def flaky(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(ppo, "iteration", flaky)
    with pytest.raises(KeyboardInterrupt):
        ppo.train(args)
    assert load_checkpoint(tmp_path / "int" / "checkpoint.pt")["iteration"] == 3
    assert len(rows(tmp_path / "int")) == 3
    monkeypatch.setattr(ppo, "iteration", real)
    out = ppo.train(dataclasses.replace(args, resume=True))
    ref = ppo.train(tiny(tmp_path, "ref", iterations=6, checkpoint_every=100))
    assert (out / "policy.safetensors").read_bytes() == (ref / "policy.safetensors").read_bytes()


def test_args_validation_names_the_field():
    with pytest.raises(ValueError, match="gamma"):
        ppo.Args(gamma=1.5)
    with pytest.raises(ValueError, match="rounds"):
        ppo.Args(rounds=0)
    with pytest.raises(ValueError, match="init_join_prob"):
        ppo.Args(init_join_prob=1.0)


def test_init_join_prob_sets_the_initial_policy(tmp_path):
    out = ppo.train(tiny(tmp_path, "init", init_join_prob=0.9, iterations=1))
    assert float(rows(out)[0]["join_rate"]) > 0.8


def test_learns_to_avoid_the_capacity_penalty(tmp_path):
    # Easy setting: from P(join) = 0.5 most episodes lose > 5 % capacity (r_pen = -1); the
    # policy must learn to join.  A larger lr than Table 4 keeps the test short.
    args = tiny(tmp_path, "learn", n_vehicles=200, episodes_per_iter=16, rounds=1,
                iterations=25, hidden=16, critic_hidden=16, lr=3e-3, update_epochs=4,
                checkpoint_every=100)
    out = ppo.train(args)
    r = [float(x["reward"]) for x in rows(out)]
    j = [float(x["join_rate"]) for x in rows(out)]
    assert np.mean(r[:3]) < -40
    assert np.mean(r[-3:]) > np.mean(r[:3]) + 30
    assert np.mean(j[-3:]) > 0.6
