"""Pieces of validate's strategy grid that need no SUMO: Kendall tau, the predicted scores."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core import sample_types
from platoonctl.core.analytic_metrics import MetricConfig, sequence_metrics
from platoonctl.core.profile import resolve_profile
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology
from platoonctl.experiments.common import model_identity, model_profile
from platoonctl.experiments.orders import (
    CAPACITY_TOL,
    OrdersConfig,
    capacity_flags,
    kendall_tau,
    order_rows,
    predicted,
    throughput_json,
    throughput_markdown,
)


@pytest.mark.parametrize(("x", "y", "tau"), [
    ([1, 2, 3, 4], [10, 20, 30, 40], 1.0),
    ([1, 2, 3, 4], [40, 30, 20, 10], -1.0),
    ([1, 2, 3], [1, 3, 2], 1 / 3),
    ([1, 2, 3, 4], [1, 2, 4, 3], 2 / 3),
])
def test_kendall_tau(x, y, tau):
    assert kendall_tau(x, y) == pytest.approx(tau)


@pytest.mark.parametrize("model", ["paper", "sumo"])
def test_predicted_scores_are_the_cores(model):
    prof = model_profile(model)
    types = sample_types(np.random.default_rng(5), 1, 100, (0.4, 0.1, 0.25, 0.25))[0]
    for s in ("ps1", "ps2"):
        gh, cap = predicted(types, s, None, 20.0, prof)
        topo = build_topology(types[None], None, TopologyConfig(Scheme(s)), v_e=20.0)
        m = sequence_metrics(topo, MetricConfig(20.0, profile=prof))
        assert (gh, cap) == (float(m.gh[0]), float(m.capacity[0]))
    gh0, _ = predicted(types, "none", None, 20.0, prof)
    assert np.isfinite(gh0)


def test_model_identity_keeps_paper_keys_and_names_the_profile():
    assert model_identity("paper") == {}
    ident = model_identity("sumo")
    assert ident == {"model": "sumo", "model_sha256": resolve_profile("sumo").hash}


def test_oracle_is_exact_under_a_calibrated_profile():
    """The oracle's capacity grid follows the profile's spacings (not v x headway): brute force
    over every join vector of small sequences agrees."""
    import itertools

    from platoonctl.core import RewardConfig
    from platoonctl.core.analytic_metrics import reward_terms
    from platoonctl.core.oracle import solve_oracle
    from platoonctl.core.types import IS_CONNECTED

    mc, rc, tc = MetricConfig(20.87, profile=resolve_profile("sumo")), RewardConfig(), TopologyConfig()
    rng = np.random.default_rng(3)
    for _ in range(12):
        t = sample_types(rng, 1, 12, (0.35, 0.35, 0.15, 0.15))
        got = solve_oracle(t, tc, mc, rc).reward[0]
        base = sequence_metrics(build_topology(t, None, TopologyConfig(Scheme.PS2)), mc)
        cidx = np.flatnonzero(IS_CONNECTED[t[0]])
        best = -np.inf
        for bits in itertools.product([0, 1], repeat=len(cidx)):
            a = np.zeros_like(t)
            a[0, cidx] = bits
            m = sequence_metrics(build_topology(t, a, tc), mc)
            best = max(best, reward_terms(m.capacity, m.gh, base.capacity, base.gh, rc,
                                          scale=mc.stability_scale(base.gh)).reward[0])
        assert got == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize(("law", "match"), [
    # a follow speed that jumps at the equilibrium gap: no reaction to the gap around it
    (lambda g, v, u, a: v + (0.1 if g > 10.0 else -0.1), "does not react to the gap"),
    # a kink finer than the finite-difference step: the step check catches it
    (lambda g, v, u, a: v + 0.01 * (g - 10.0) + 0.5 * abs(((g - 10.0) * 1e3) % 2 - 1) * 1e-3,
     "10x smaller step"),
])
def test_a_law_that_cannot_be_linearised_is_named(law, match):
    """The calibrate checks on the law itself (the probe in SUMO supplies ``follow``)."""
    from platoonctl.errors import ScenarioError
    from platoonctl.sumo.calibrate import operating_point

    with pytest.raises(ScenarioError, match=r"^vType 'x': .* at v_e 20") as exc:
        operating_point(law, 20.0, 0.1, (5.0, 2.0), "vType 'x'")
    assert match in str(exc.value)


def test_validate_reward_section_without_ps2_says_so():
    from platoonctl.experiments.orders import reward_markdown, reward_rows

    runs = [{"drivers": "paper", "dynamics": "sumo", "p_cav": 0.4, "strategy": s, "rep": 0,
             "flow_measured": 2000.0, "speed_sd_int_x": 10.0} for s in ("ps1", "none")]
    assert reward_rows(runs, ("ps1", "none")) == []
    md = reward_markdown([], ("ps1", "none"), {"sumo": resolve_profile("sumo")}, 20.0)
    assert md.startswith("\n## (e) the reward measured") and "PS2 is not in the grid" in md


def test_throughput_flags_a_strategy_off_its_capacity():
    """(c): a strategy whose mean settled flow misses the profile's capacity of the topology
    it forms by more than 1 % is flagged in the rows, the markdown and throughput.json."""
    cfg = OrdersConfig(dynamics=("sumo",), penetrations=(0.4,), replications=2,
                       strategies=("drl", "ps2", "ps1", "none"),
                       policy_file="policies/drl_sumo.safetensors")  # a drl grid names its policy
    miss = {"drl": -0.034, "ps2": -1e-7, "ps1": 0.0095, "none": float("nan")}
    runs = [{"drivers": "paper", "dynamics": "sumo", "p_cav": 0.4, "strategy": s, "rep": r,
             "gh_profile": -1.0, "capacity_profile": 2600.0 + r,
             "flow_measured": (2600.0 + r) * (1 + m), "speed_sd_int_x": 20.0 + r,
             "amp_max": 1.0} for s, m in miss.items() for r in range(2)]
    orders = order_rows(runs, cfg, {"sumo": resolve_profile("sumo")})
    (o,) = orders
    assert o["flag_drl"] and not o["flag_ps2"] and not o["flag_ps1"] and o["flag_none"]
    assert o["miss_drl"] == pytest.approx(-0.034) and abs(o["miss_ps1"]) < CAPACITY_TOL
    flags = capacity_flags(orders, cfg.strategies)
    assert [f["strategy"] for f in flags] == ["drl", "none"]
    md = throughput_markdown(orders, cfg.strategies)
    assert md.count("%) **FLAG**") == 2 and "drl (paper drivers, sumo, P_CAV 0.4: -3.40 %)" in md
    js = throughput_json(orders, cfg.strategies)
    assert js["tolerance"] == CAPACITY_TOL and len(js["cells"]) == 4
    assert [c["flagged"] for c in js["cells"]] == [True, False, False, True]
    quiet = order_rows([r for r in runs if r["strategy"] in ("ps2", "ps1")],
                       OrdersConfig(strategies=("ps2", "ps1")), {"sumo": resolve_profile("sumo")})
    assert "No strategy's settled flow" in throughput_markdown(quiet, ("ps2", "ps1"))
