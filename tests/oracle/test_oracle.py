"""The oracle against brute force over every action vector, on small random sequences."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from platoonctl.core import (
    MetricConfig,
    ModelParams,
    Penetration,
    RewardConfig,
    TopologyConfig,
    build_topology,
    parse_types,
    reward_terms,
    sample_types,
    sequence_metrics,
)
from platoonctl.core.oracle import OraclePolicy, solve_oracle
from platoonctl.core.types import IS_CONNECTED


def _rewards(types, actions, tc, mc, rc):
    """Reward of each action row on the same sequence, as the training environment computes it."""
    T = np.repeat(types[None], len(actions), axis=0)
    topo = build_topology(T, actions, tc, v_e=mc.v_e)
    base = build_topology(T, None, replace(tc, scheme="ps2"), v_e=mc.v_e)
    m, b = sequence_metrics(topo, mc), sequence_metrics(base, mc)
    return reward_terms(m.capacity, m.gh, b.capacity, b.gh, rc,
                        scale=mc.stability_scale(b.gh)).reward


def _brute_force(types, tc, mc, rc) -> float:
    c = np.flatnonzero(IS_CONNECTED[types])
    combos = np.array(list(itertools.product((0, 1), repeat=len(c))), dtype=np.int8)
    acts = np.zeros((len(combos), len(types)), dtype=np.int8)
    acts[:, c] = combos
    return float(_rewards(types, acts, tc, mc, rc).max())


def _case(rng):
    n = int(rng.integers(2, 15))
    types = rng.choice(4, size=n, p=rng.dirichlet(np.ones(4))).astype(np.int8)
    tc = TopologyConfig(
        l_max=[None, 2, 3, 4, 6][rng.integers(5)],
        bridging=["table2", "loose"][rng.integers(2)],
        comm_range_m=float(rng.choice([300.0, 60.0, 35.0])),
    )
    mc = MetricConfig(v_e=float(rng.uniform(15.0, 25.0)))
    rc = RewardConfig(
        w_penalty=float(rng.choice([100.0, 100.0, 1.0, 0.0])),
        penalty_threshold=float(rng.choice([0.05, 0.05, 0.01])),
    )
    return types, tc, mc, rc


@pytest.mark.parametrize("seed", range(12))
def test_oracle_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    for _ in range(25):
        types, tc, mc, rc = _case(rng)
        best = _brute_force(types, tc, mc, rc)
        res = solve_oracle(types, tc, mc, rc)
        assert res.reward == pytest.approx(best, abs=1e-9, rel=1e-12), (types, tc, mc, rc)
        # the returned actions reproduce the reward through the core
        again = _rewards(types, res.actions[None], tc, mc, rc)[0]
        assert again == pytest.approx(res.reward, abs=1e-12)
        assert res.reward >= -1e-12  # never below PS2 (which scores 0)


def test_measured_spacing_equals_brute_force():
    """SUMO face: the range check on measured distances; the oracle stays exact."""
    rng = np.random.default_rng(99)
    for _ in range(40):
        types, tc, mc, rc = _case(rng)
        sp = rng.uniform(5.0, 60.0, size=types.shape)
        T = np.repeat(types[None], 2 ** int(IS_CONNECTED[types].sum()), axis=0)
        c = np.flatnonzero(IS_CONNECTED[types])
        acts = np.zeros(T.shape, dtype=np.int8)
        acts[:, c] = np.array(list(itertools.product((0, 1), repeat=len(c))), dtype=np.int8)
        SP = np.repeat(sp[None], len(T), axis=0)
        topo = build_topology(T, acts, tc, spacing_m=SP)
        base = build_topology(T, None, replace(tc, scheme="ps2"), spacing_m=SP)
        m, b = sequence_metrics(topo, mc), sequence_metrics(base, mc)
        best = reward_terms(m.capacity, m.gh, b.capacity, b.gh, rc,
                            scale=mc.stability_scale(b.gh)).reward.max()
        res = solve_oracle(types, tc, mc, rc, spacing_m=sp)
        assert res.reward == pytest.approx(best, abs=1e-9, rel=1e-12)
        np.testing.assert_array_equal(
            OraclePolicy(tc, mc, rc).act_batch(types, spacing_m=sp), res.actions
        )


def test_batch_equals_rows_and_terms_are_consistent():
    rng = np.random.default_rng(7)
    types = sample_types(rng, 12, 60, Penetration())
    for tc in (TopologyConfig(), TopologyConfig(l_max=5)):
        mc = MetricConfig(v_e=21.0)
        rc = RewardConfig()
        res = solve_oracle(types, tc, mc, rc)
        assert res.actions.shape == types.shape and res.actions.dtype == np.int8
        assert not res.actions[~IS_CONNECTED[types]].any()
        for i in (0, 5, 11):
            one = solve_oracle(types[i], tc, mc, rc)
            assert one.reward == pytest.approx(res.reward[i], abs=1e-9)
        total = 0.5 * res.r_capacity + 0.5 * res.r_stability + 100 * res.r_penalty
        np.testing.assert_allclose(res.reward, total, atol=1e-9)
        assert (res.reward >= -1e-12).all()
        # a local check at N = 60: no single flip of a C vehicle's action improves the reward
        for i in (0, 3):
            c = np.flatnonzero(IS_CONNECTED[types[i]])
            flips = np.repeat(res.actions[i][None], len(c), axis=0)
            flips[np.arange(len(c)), c] ^= 1
            assert _rewards(types[i], flips, tc, mc, rc).max() <= res.reward[i] + 1e-9


def test_gain_appears_above_20_mps():
    """SPEC §6 sensitivity: near-zero gain at 20 m/s, clearly positive at 21.5 m/s."""
    types = sample_types(np.random.default_rng(3), 8, 400, Penetration())
    r20 = solve_oracle(types, metric_cfg=MetricConfig(v_e=20.0)).reward.mean()
    r215 = solve_oracle(types, metric_cfg=MetricConfig(v_e=21.5)).reward.mean()
    assert 0 <= r20 < 1.0 and r215 > 3.0


def test_policy_face():
    types = parse_types("CAV HV CAV CHV CHV AV CAV CAV")
    pol = OraclePolicy(metric_cfg=MetricConfig(v_e=21.5))
    assert pol.name == "oracle"
    a = pol.act_batch(types)
    assert a.shape == types.shape
    np.testing.assert_array_equal(pol.act_batch(types[None])[0], a)


def test_degenerate_inputs():
    one = solve_oracle(parse_types("CAV"))
    assert one.actions.tolist() == [0]
    hs = solve_oracle(parse_types("HV AV HV"))  # no decisions: equals PS2
    assert hs.reward == pytest.approx(0.0)


def test_headways_off_grid_rejected():
    params = ModelParams(headways_s=(0.6, 0.8, 0.6 + np.pi / 10, 1.2, 1.4, 1.8))
    with pytest.raises(ValueError, match="headways_s"):
        solve_oracle(parse_types("CAV CAV CHV"), metric_cfg=MetricConfig(params=params))


@pytest.mark.parametrize("v_e", [20.0, 20.87])
def test_calibrated_profile_never_falls_off_the_capacity_cliff(v_e):
    # a profile's spacing changes lie on the DP's grid only to 0.1 %: a point just below the
    # 5 % capacity-loss threshold on the grid was truly above it (penalised, reward ~ -97)
    # in 2-5 % of 1000-vehicle sequences; every eligible vehicle joined (reward 0) beats that
    from platoonctl.core.profile import resolve_profile

    mc = MetricConfig(v_e=v_e, profile=resolve_profile("sumo"))
    rng = np.random.default_rng(5)
    t = rng.choice(4, size=(60, 1000), p=[0.3, 0.3, 0.2, 0.2]).astype(np.int8)
    r = solve_oracle(t, TopologyConfig(), mc, RewardConfig())
    assert (r.reward >= -1e-9).all()  # never worse than PS2 (all joined)
    assert (r.r_penalty == 0).all()  # at these speeds the optimum stays above the cliff
    joined = solve_oracle(t, TopologyConfig(), mc, RewardConfig(w_penalty=1e6))
    np.testing.assert_allclose(r.reward, joined.reward, atol=1e-9)  # the penalty never binds
