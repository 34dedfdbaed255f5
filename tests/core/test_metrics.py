"""Capacity, G_h and platoon statistics (SPEC §6) against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoonctl.core import (
    MetricConfig,
    Penetration,
    RewardConfig,
    TopologyConfig,
    build_topology,
    parse_types,
    reward_terms,
    sample_types,
    sequence_metrics,
)
from platoonctl.core.analytic_metrics import pattern_counts, platoon_stats
from tests.core.reference import reference_capacity, reference_topology

V, S0, L = 20.0, 2.0, 5.0


def _idm_term(T: float, v: float = V) -> float:
    """The IDM stability term written out (a = 1, b = 2, v0 = 33.3, delta = 4, s0 = 2)."""
    a, b, v0, d = 1.0, 2.0, 33.3, 4.0
    sstar = S0 + v * T
    se = sstar / math.sqrt(1 - (v / v0) ** d)
    f_s = 2 * a * sstar**2 / se**3
    f_v = -a * (d * v ** (d - 1) / v0**d + 2 * T * sstar / se**2)
    f_dv = a * sstar * v / (se**2 * math.sqrt(a * b))
    return (f_v**2 - 2 * f_s - 2 * f_v * f_dv) / f_s**2


def _metrics(text: str, **cfg):
    topo = build_topology(parse_types(text), config=TopologyConfig(**cfg))
    return topo, sequence_metrics(topo)


def test_two_cavs() -> None:
    # one pair, PA (0.6 s): C = 3600 * 20 / (20 * 0.6 + 2 + 5) = 72000 / 19
    _, m = _metrics("CAV CAV")
    assert m.capacity[0] == pytest.approx(72000 / 19)  # 3789.47 veh/h
    # G_h = the PA term = 2.49609375 / 7.91015625 (see test_models)
    assert m.gh[0] == pytest.approx(2.49609375 / 7.91015625)
    assert (m.n_platoons[0], m.mean_size[0], m.max_size[0]) == (1, 2.0, 2)


def test_cav_hv_chv() -> None:
    # PS2: [CAV HV CHV], pairs H (1.8 s) and PH (0.8 s): spacings 20*1.8+7 = 43, 20*0.8+7 = 23
    # mean 33 m -> C = 72000 / 33 = 2181.8 veh/h;  G_h = (term_H + term_PH) / 2
    _, m = _metrics("CAV HV CHV")
    assert m.capacity[0] == pytest.approx(72000 / 33)
    assert m.gh[0] == pytest.approx((_idm_term(1.8) + _idm_term(0.8)) / 2)
    assert _idm_term(1.8) == pytest.approx(-1.8844, abs=5e-5)
    # PS1: no bridge, pairs H and H (CHV behind an H outside a platoon): 72000 / 43
    _, m = _metrics("CAV HV CHV", scheme="ps1")
    assert m.capacity[0] == pytest.approx(72000 / 43)
    assert m.gh[0] == pytest.approx(_idm_term(1.8))
    assert (m.n_platoons[0], m.max_size[0]) == (0, 0)


def test_mixed_five() -> None:
    # [CHV CAV] AV [CAV CHV] under PS1 (no bridge); pairs: PA 0.6, A 1.4, A 1.4, PH 0.8
    # spacings 19, 35, 35, 23 -> mean 28 m -> C = 72000 / 28 = 2571.4 veh/h
    topo, m = _metrics("CHV CAV AV CAV CHV", scheme="ps1")
    assert m.counts[0].tolist() == [1, 1, 0, 0, 2, 0]  # PA PH CA CH A H
    assert m.capacity[0] == pytest.approx(72000 / 28)
    acc = (0.322**2 - 2 * 0.23 + 2 * 0.322 * 0.07) / 0.23**2
    pa = 2.49609375 / 7.91015625
    assert m.gh[0] == pytest.approx((pa + 2 * acc + _idm_term(0.8)) / 4)
    assert (m.n_platoons[0], m.mean_size[0], m.max_size[0]) == (2, 2.0, 2)
    # PS2 bridges the AV: one platoon of 5, pairs PA A PA PH
    topo, m = _metrics("CHV CAV AV CAV CHV")
    assert m.counts[0].tolist() == [2, 1, 0, 0, 1, 0]
    assert m.capacity[0] == pytest.approx(3600 * 20 / ((19 + 35 + 19 + 23) / 4))
    assert (m.n_platoons[0], m.mean_size[0], m.max_size[0]) == (1, 5.0, 5)


def test_capacity_matches_reference_on_random_sequences() -> None:
    rng = np.random.default_rng(3)
    types = sample_types(rng, 8, 60, Penetration())
    topo = build_topology(types)
    m = sequence_metrics(topo)
    names = ["CAV", "CHV", "AV", "HV"]
    for r in range(8):
        ref = reference_topology([names[t] for t in types[r]])
        assert m.capacity[r] == pytest.approx(reference_capacity(ref.pattern))


def test_platoon_stats_by_hand() -> None:
    # l_max 4: [CAV HV CHV CAV], the next CAV would make 5 so stays alone, three HV, [CAV CHV]
    # -> 2 platoons, mean (4 + 2) / 2 = 3, max 4
    topo = build_topology(parse_types("CAV HV CHV CAV CAV HV HV HV CAV CHV AV"), [1] * 11,
                          TopologyConfig(l_max=4))
    st = platoon_stats(topo)
    assert (st.n_platoons[0], st.mean_size[0], st.max_size[0]) == (2, 3.0, 4)


def test_ps2_capacity_at_25_percent_each() -> None:
    # SPEC §6: about 2.2 thousand veh/h with PS2 at 25 % of each type (paper: 2217)
    rng = np.random.default_rng(0)
    types = sample_types(rng, 20, 1000, Penetration())
    m2 = sequence_metrics(build_topology(types))
    m1 = sequence_metrics(build_topology(types, config=TopologyConfig(scheme="ps1")))
    assert 2150 < m2.capacity.mean() < 2250
    assert (m2.capacity > m1.capacity).all()  # bridging only tightens headways
    assert (m2.gh > m1.gh).mean() > 0.9


def test_pattern_counts_and_empty_pairs() -> None:
    counts = pattern_counts(np.array([[-1, 0, 0, 5], [-1, 4, 4, 4]]))
    assert counts.tolist() == [[2, 0, 0, 0, 0, 1], [0, 0, 0, 0, 3, 0]]
    m = sequence_metrics(build_topology(parse_types("CAV")))
    assert np.isnan(m.capacity[0]) and np.isnan(m.gh[0])


def test_metric_config_units() -> None:
    cfg = MetricConfig()
    # v T_j + s0 + L per pattern [m]
    assert cfg.pair_spacing().tolist() == pytest.approx([19, 23, 27, 31, 35, 43])
    with pytest.raises(ValueError, match="v_ref"):
        MetricConfig(v_e=-1.0)
    with pytest.raises(ValueError, match="v_ref"):
        MetricConfig(v_e=40.0)


def test_reward_terms_by_hand() -> None:
    # capacity -4 % (no penalty), G_h from -2 to -1.5 (+25 % of |G_base|)
    r = reward_terms(np.array([1920.0]), np.array([-1.5]), np.array([2000.0]), np.array([-2.0]),
                     RewardConfig(), scale=np.array([2.0]))
    assert r.r_capacity[0] == pytest.approx(-4.0)
    assert r.r_stability[0] == pytest.approx(25.0)
    assert r.r_penalty[0] == 0.0
    assert r.reward[0] == pytest.approx(0.5 * -4 + 0.5 * 25)
    # capacity -6 %: penalty -1, weighted by 100
    r = reward_terms(np.array([1880.0]), np.array([-2.0]), np.array([2000.0]), np.array([-2.0]),
                     RewardConfig(), scale=np.array([2.0]))
    assert r.r_penalty[0] == -1.0
    assert r.reward[0] == pytest.approx(0.5 * -6 - 100)
