"""IPPO and MADDPG trainers: learning on a tiny task, determinism, resume, policy files, CLI,
and the comparison command end to end (tiny)."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from platoonctl.cli import main  # noqa: E402
from platoonctl.policy.drl import load_policy  # noqa: E402
from platoonctl.train import ippo, maddpg  # noqa: E402
from platoonctl.train.common import load_checkpoint  # noqa: E402
from platoonctl.train.env import TopoVecEnv  # noqa: E402

torch.set_num_threads(1)


def tiny(mod, tmp_path, name, **kw):
    base = dict(out=str(tmp_path / name), n_vehicles=30, episodes_per_iter=4, rounds=2,
                iterations=4, checkpoint_every=2, progress=False, threads=1, hidden=8,
                critic_hidden=8, plot=False, val_every=2, val_episodes=3)
    if mod is maddpg:
        base |= dict(buffer_units=32, batch_units=4, learning_starts=4, updates_per_iter=2,
                     critic_warmup=1)
    else:
        base |= dict(update_epochs=2, minibatches=2)
    return mod.Args(**{**base, **kw})


def rows(out):
    with (out / "progress.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def p_join(actor, cfg, seed=999):
    """Mean P(join) of the actor on round-0 observations of held-out sequences."""
    env = TopoVecEnv(cfg, seed=seed)
    obs, _ = env.reset()
    with torch.no_grad():
        return float(torch.sigmoid(actor(torch.from_numpy(obs[env.agent_mask]))).mean())


# Easy task: one round, 20 vehicles.  From P(join) = 0.5 most episodes lose > 5 % capacity
# (r_pen = -1, reward about -50); joining everything (PS2) gives 0.  Larger lr than the
# defaults keeps the tests short.
EASY = dict(n_vehicles=20, episodes_per_iter=64, rounds=1, threads=1, progress=False)


def test_ippo_update_learns_to_join(tmp_path):
    tr = ippo.IPPO(ippo.Args(out=str(tmp_path), lr=3e-3, **EASY))
    p0 = p_join(tr.actor, tr.args.env_config())
    r = [tr.iteration()["reward"] for _ in range(8)]
    assert abs(p0 - 0.5) < 0.05
    assert p_join(tr.actor, tr.args.env_config()) > 0.75
    assert np.mean(r[-2:]) > np.mean(r[:2]) + 20


def test_ippo_critic_sees_only_the_local_observation():
    gen = torch.Generator().manual_seed(0)
    c = ippo.LocalCritic(16, gen)
    x = torch.rand(6, 11)
    y = x.clone()
    y[1:] = torch.rand(5, 11)  # every other agent changes
    with torch.no_grad():
        assert torch.equal(c(x)[0], c(y)[0])
    assert c.net[0].in_features == 11


def test_relaxed_bernoulli_is_a_bernoulli_sample_with_a_gradient():
    gen = torch.Generator().manual_seed(0)
    logit = torch.full((40000,), 0.8, requires_grad=True)
    a = maddpg.relaxed_bernoulli_st(logit, 0.5, gen)
    assert set(torch.unique(a.detach()).tolist()) <= {0.0, 1.0}
    assert abs(float(a.detach().mean()) - float(torch.sigmoid(torch.tensor(0.8)))) < 0.01
    a.sum().backward()
    # d(join)/d(logit) >= 0 through the relaxation (0 only where the noise saturates it)
    assert (logit.grad >= 0).all() and float(logit.grad.mean()) > 0.1


def test_maddpg_critic_fits_and_actor_ascends_q():
    # random-join data only: the critic must find that Q grows with the join share, and the
    # actor steps on it must raise P(join) (the deterministic policy gradient objective)
    args = maddpg.Args(out="unused", explore_random=1.0, buffer_units=256, batch_units=16,
                       critic_lr=3e-3, lr=3e-3, **EASY)
    tr = maddpg.MADDPG(args)
    for _ in range(4):
        tr.rollout()
    fixed = tr.buf.sample(64, tr.gen)
    l0 = tr.critic_step(fixed)
    for _ in range(150):
        tr.critic_step(tr.buf.sample(16, tr.gen))
    assert tr.critic_step(fixed) < 0.5 * l0
    p0 = p_join(tr.actor, args.env_config())
    q0 = -float(tr.actor_loss(fixed).detach())
    for _ in range(30):
        tr.actor_step(tr.buf.sample(16, tr.gen))
    assert p_join(tr.actor, args.env_config()) > p0 + 0.2
    assert -float(tr.actor_loss(fixed).detach()) > q0


def test_maddpg_trainer_learns_to_join(tmp_path):
    args = maddpg.Args(out=str(tmp_path), learning_starts=16, batch_units=16, buffer_units=256,
                       lr=3e-3, critic_lr=3e-3, updates_per_iter=16, critic_warmup=50,
                       **EASY)
    tr = maddpg.MADDPG(args)
    for _ in range(10):
        tr.iteration()
    assert p_join(tr.actor, args.env_config()) > 0.8


@pytest.mark.parametrize("mod", [ippo, maddpg], ids=["ippo", "maddpg"])
def test_same_seed_same_weights_resume_bit_for_bit(tmp_path, mod):
    a = mod.train(tiny(mod, tmp_path, "a"))
    b = mod.train(tiny(mod, tmp_path, "b"))
    c = mod.train(tiny(mod, tmp_path, "c", seed=2))
    w = (a / "policy.safetensors").read_bytes()
    assert w == (b / "policy.safetensors").read_bytes() and rows(a) == rows(b)
    assert w != (c / "policy.safetensors").read_bytes()
    assert len(rows(a)) == 4 and rows(a)[-1]["env_steps"] == str(4 * 4 * 2)
    part = mod.train(tiny(mod, tmp_path, "part", iterations=2))
    assert load_checkpoint(part / "checkpoint.pt")["iteration"] == 2
    res = mod.train(tiny(mod, tmp_path, "part", resume=True))
    assert (res / "policy.safetensors").read_bytes() == w and rows(res) == rows(a)
    assert load_checkpoint(res / "checkpoint.pt")["trainer"]["actor"]  # weights-only load


def test_resume_refuses_another_algorithms_checkpoint(tmp_path):
    ippo.train(tiny(ippo, tmp_path, "x", iterations=2))
    with pytest.raises(ValueError, match="ippo"):
        maddpg.train(tiny(maddpg, tmp_path, "x", resume=True))


@pytest.mark.parametrize("mod,cls", [(ippo, ippo.IPPO), (maddpg, maddpg.MADDPG)],
                         ids=["ippo", "maddpg"])
def test_exported_policy_round_trip(tmp_path, mod, cls):
    out = mod.train(tiny(mod, tmp_path, "p", iterations=4, val_every=1))
    # policy.* is the best validated policy, policy_last.* the last iterate (= checkpoint)
    side = json.loads((out / "policy.json").read_text())
    vals = [float(r["val_reward"]) for r in rows(out)]
    assert side["training"]["val_reward"] == pytest.approx(max(vals), rel=1e-8)
    assert side["training"]["selected_iteration"] == 1 + int(np.argmax(vals))
    pol = load_policy(out / "policy_last.safetensors")
    assert pol.meta["algo"] == cls.algo
    tr = cls(tiny(mod, tmp_path, "q", iterations=2))
    tr.load_state_dict(load_checkpoint(out / "checkpoint.pt")["trainer"])
    obs = np.random.default_rng(0).random((400, 11), dtype=np.float32)
    with torch.no_grad():
        logit = tr.actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(pol.logits(obs), logit, atol=1e-5)
    np.testing.assert_array_equal(pol.act(obs), (logit > 0).astype(np.int8))


def test_train_cli_selects_the_algorithm(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["train", "--algo", "maddpg", "--out", str(out), "--iterations", "2",
                 "--n", "30", "--episodes-per-iter", "4", "--rounds", "1", "--threads", "1",
                 "--no-progress"]) == 0
    assert json.loads((out / "policy.json").read_text())["algo"] == "maddpg"
    assert json.loads((out / "args.json").read_text())["algo"] == "maddpg"
    assert main(["evaluate", "--policy", str(out / "policy"), "--seeds", "4", "--n", "40",
                 "--no-oracle"]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["train", "--algo", "sac"])
    assert e.value.code == 2


def test_compare_bad_input_is_one_line_exit_2(capsys):
    assert main(["compare", "--algos", "ppo,sac"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "algos" in err[0]
    assert main(["compare", "--env-steps", "3"]) == 2


def test_compare_end_to_end_tiny(tmp_path):
    from platoonctl.train.compare import CompareConfig, compare

    cfg = CompareConfig(out=str(tmp_path / "cmp"), seeds=2, env_steps=8, episodes_per_iter=4,
                        rounds=2, n_vehicles=30, eval_sequences=4, jobs=1, threads=1, smooth=2,
                        run_plots=False)
    out = compare(cfg, progress=False)
    with (out / "final_values.csv").open() as f:
        summ = {r["method"]: r for r in csv.DictReader(f)}
    assert {"PPO-CTDE", "IPPO", "MADDPG", "PS2", "PS1", "oracle"} <= set(summ)
    assert float(summ["PS2"]["eval_reward"]) == 0.0
    with (out / "final_per_seed.csv").open() as f:
        per = list(csv.DictReader(f))
    assert len(per) == 6
    for r in per:  # the oracle is the exact optimum of the same reward on the same sequences
        assert float(r["eval_gap_to_oracle"]) >= -1e-9
    assert (out / "compare.png").stat().st_size > 10_000
    assert "MADDPG" in (out / "final_values.md").read_text()
    before = (out / "runs" / "ippo" / "seed1" / "policy.safetensors").stat().st_mtime_ns
    compare(dataclasses.replace(cfg), progress=False)  # finished runs are skipped
    assert (out / "runs" / "ippo" / "seed1" / "policy.safetensors").stat().st_mtime_ns == before


@pytest.mark.parametrize("mod,cls", [(ippo, ippo.IPPO), (maddpg, maddpg.MADDPG)],
                         ids=["ippo", "maddpg"])
def test_init_join_prob_sets_the_initial_policy(tmp_path, mod, cls):
    tr = cls(tiny(mod, tmp_path, "i", init_join_prob=0.9))
    assert abs(p_join(tr.actor, tr.args.env_config()) - 0.9) < 0.02
    with pytest.raises(ValueError, match="init_join_prob"):
        tiny(mod, tmp_path, "j", init_join_prob=1.0)
