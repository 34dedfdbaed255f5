"""Oracle-guided initialisation (behaviour cloning) and the deployment threshold."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from platoonctl.errors import PolicyError  # noqa: E402
from platoonctl.policy.drl import load_policy, paths, save_policy  # noqa: E402
from platoonctl.train import bc, ppo  # noqa: E402
from platoonctl.train.env import draw_types  # noqa: E402
from platoonctl.train.evaluation import EvalSetting  # noqa: E402


def tiny_task(v_e=21.0, n_seq=8, n=60):
    args = ppo.Args(n_vehicles=n, rounds=2, v_e=v_e)
    cfg = args.env_config()
    s = EvalSetting(v_e, 2, cfg.topology, cfg.reward)
    return draw_types(np.random.default_rng(5), cfg, n_seq), s


def test_bc_step_reduces_its_loss_and_matches_oracle_labels_better():
    types, s = tiny_task()
    hard, soft = bc.oracle_labels(types, s)
    assert np.array_equal(soft, hard.astype(np.float32))  # no extra budgets: hard targets
    c = types < 2
    assert 0 < hard[c].mean() < 1  # at 21 m/s the oracle lets some C vehicles leave
    gen = torch.Generator().manual_seed(0)
    actor = ppo.Actor(16, gen)
    x, y = bc.dagger_dataset(None, types, hard, soft, s)
    assert x.shape == (2 * c.sum(), 11) and y.shape == (2 * c.sum(),)
    before = bc.bc_loss(actor, x, y)
    losses = bc.bc_fit(actor, x, y, gen, steps=60)
    after = bc.bc_loss(actor, x, y)
    assert after < before - 0.1 and losses[-1] < losses[0]
    # DAgger: the actor's own round states are added (K - 1 more blocks)
    x2, _ = bc.dagger_dataset(actor, types, hard, soft, s)
    assert len(x2) == (1 + s.rounds) * c.sum()


def test_soft_budget_targets_are_shares_in_unit_interval():
    types, s = tiny_task()
    hard, soft = bc.oracle_labels(types, s, budgets=(0.0, 0.02))
    assert soft.min() >= 0 and soft.max() <= 1
    assert set(np.unique(np.round(soft * 3))) <= {0.0, 1.0, 2.0, 3.0}
    # budget 0: leaving costs capacity, so the oracle joins everywhere it can -> soft >= 1/3 there
    assert (soft[hard == 1] >= 1 / 3 - 1e-6).all()


def test_unique_rows_gives_the_same_weighted_loss():
    rng = np.random.default_rng(0)
    x = rng.integers(0, 3, size=(500, 11)).astype(np.float32) / 2
    x[:, 4:] = 0.25  # few distinct rows, as with the real (discrete) observations
    y = rng.integers(0, 2, size=500).astype(np.float32)
    u, ym, w = bc.unique_rows(x, y)
    assert w.sum() == 500 and len(u) < 500
    actor = ppo.Actor(8, torch.Generator().manual_seed(1))
    with torch.no_grad():
        full = bc.bc_loss(actor, x, y)
        z = actor(torch.from_numpy(u))
        agg = float((torch.nn.functional.binary_cross_entropy_with_logits(
            z, torch.from_numpy(ym), reduction="none") * torch.from_numpy(w / w.sum())).sum())
    assert abs(full - agg) < 1e-5


def test_choose_threshold_is_the_best_of_its_table():
    types, s = tiny_task(n_seq=6)
    actor = ppo.Actor(8, torch.Generator().manual_seed(2))
    thr, table = bc.choose_threshold(actor, types, s, thresholds=(0.2, 0.5, 0.8), refine=0.1)
    assert thr in table and len(table) > 3
    assert table[thr]["reward"] == max(r["reward"] for r in table.values())


def test_threshold_is_read_back_from_the_json_and_used_by_act(tmp_path):
    w = [np.zeros((1, 11), np.float32)]
    b = [np.array([0.0], np.float32)]  # P(join) = 0.5 everywhere
    obs = np.zeros((3, 11), np.float32)
    save_policy(tmp_path / "lo", w, b, {"join_threshold": 0.3})
    save_policy(tmp_path / "hi", w, b, {"join_threshold": 0.7})
    lo, hi = load_policy(tmp_path / "lo"), load_policy(tmp_path / "hi")
    assert lo.threshold == 0.3 and hi.threshold == 0.7
    assert lo.act(obs).tolist() == [1, 1, 1] and hi.act(obs).tolist() == [0, 0, 0]


def test_old_policy_file_without_threshold_loads_with_half(tmp_path):
    w = [np.zeros((1, 11), np.float32)]
    save_policy(tmp_path / "old", w, [np.array([0.1], np.float32)], {})
    _, j = paths(tmp_path / "old")
    side = json.loads(j.read_text())
    side.pop("join_threshold", None)
    j.write_text(json.dumps(side))
    pol = load_policy(tmp_path / "old")
    assert pol.threshold == 0.5
    assert pol.act(np.zeros((2, 11), np.float32)).tolist() == [1, 1]  # logit 0.1 > 0


def test_shipped_v1_policy_still_loads_with_half():
    from platoonctl.policy.base import POLICY_DIR

    pol = load_policy(POLICY_DIR / "drl_v1_ve20.87")
    assert "join_threshold" not in pol.meta and pol.threshold == 0.5


@pytest.mark.parametrize("bad", [0.0, 1.0, "x", True])
def test_bad_threshold_is_a_policy_error(tmp_path, bad):
    save_policy(tmp_path / "b", [np.zeros((1, 11), np.float32)], [np.zeros(1, np.float32)],
                {"join_threshold": bad})
    with pytest.raises(PolicyError, match="join_threshold"):
        load_policy(tmp_path / "b")


def test_train_with_bc_warmstart_only_exports_a_tuned_threshold(tmp_path):
    args = ppo.Args(out=str(tmp_path / "r"), n_vehicles=40, rounds=2, iterations=0,
                    bc_warmstart=2, bc_sequences=6, bc_steps=30, tune_threshold=True,
                    progress=False, threads=1, hidden=8, critic_hidden=8, plot=False,
                    val_episodes=3, v_e=21.0)
    out = ppo.train(args)
    pol = load_policy(out / "policy")
    info = pol.meta["training"]["bc"]
    assert info["loss_last"] < info["loss_first"]
    assert 0 < pol.threshold < 1 and pol.meta["join_threshold"] == pol.threshold
    assert "reward" in pol.meta["training"]["threshold_val"]


def test_defaults_unchanged_and_iterations_zero_needs_bc():
    a = ppo.Args()
    assert (a.bc_warmstart, a.tune_threshold, a.bc_budgets) == (0, False, ())
    with pytest.raises(ValueError, match="iterations"):
        ppo.Args(iterations=0)
    with pytest.raises(ValueError, match="bc_warmstart"):
        ppo.Args(bc_warmstart=-1)


def test_shipped_v2_policy_has_its_threshold_and_a_name():
    from platoonctl.policy.base import POLICY_DIR, SHIPPED_POLICIES

    pol = load_policy(POLICY_DIR / SHIPPED_POLICIES["drl-v2-ve20.87"])
    assert 0 < pol.threshold < 0.5 and pol.meta["training_args"]["bc_warmstart"] > 0
