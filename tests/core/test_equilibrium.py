"""core.equilibrium: the road at equilibrium under a calibrated profile (pure)."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.equilibrium import (
    equilibrium_spacings,
    joined_not_longer,
    loose_patterns,
    loose_spacings,
    spacing_table,
)
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.profile import resolve_profile
from platoonctl.core.topology import TopologyConfig, build_topology
from platoonctl.core.types import NO_PATTERN, Pattern, parse_types

PROFILE = resolve_profile("sumo")


def test_loose_patterns_are_the_empty_topology_s() -> None:
    rng = np.random.default_rng(3)
    types = rng.integers(0, 4, size=(6, 50)).astype(np.int8)
    assert np.array_equal(loose_patterns(types), build_topology(types, np.zeros_like(types)).pattern)
    tab = spacing_table(PROFILE, np.array([20.0, 20.5, 20.0, 21.0, 20.5, 20.0]))
    assert np.array_equal(tab[1], PROFILE.spacings(20.5)) and np.array_equal(tab[0], tab[2])


def test_joined_spacings_are_never_longer_on_the_builtin_grid() -> None:
    """What makes "can it join" a static fact (core.equilibrium): the oracle and the credit
    rely on it."""
    assert all(joined_not_longer(PROFILE.spacings(v)) for v in PROFILE.v_e)


def test_equilibrium_spacings_read_the_table_per_row() -> None:
    pat = np.array([[NO_PATTERN, Pattern.PA, Pattern.H], [NO_PATTERN, Pattern.A, Pattern.CA]])
    tab = spacing_table(PROFILE, np.array([20.0, 21.0]))
    out = equilibrium_spacings(pat, tab)
    assert out[0, 0] == out[1, 0] == 0.0  # the first vehicle: no pattern, as SUMO measures it
    assert out[0, 1] == PROFILE.spacings(20.0)[Pattern.PA]
    assert out[1, 2] == PROFILE.spacings(21.0)[Pattern.CA]
    assert np.array_equal(equilibrium_spacings(pat[0], tab[0]), out[0])
    with pytest.raises(ValueError, match="table"):
        equilibrium_spacings(pat, np.zeros((3, 6)))


def test_paper_model_keeps_its_analytic_range_check() -> None:
    """No profile: no loose road (build_topology's own v_e x joined headways, bit for bit)."""
    types = parse_types("CAV AV CAV CHV")
    assert MetricConfig(20.0).loose_spacing(types) is None
    assert MetricConfig(20.0, profile=resolve_profile("paper")).loose_spacing(types) is None
    sp = MetricConfig(20.0, profile=PROFILE).loose_spacing(types)
    assert sp is not None and np.array_equal(sp, loose_spacings(types, PROFILE.spacings(20.0)))


def test_oracle_under_a_profile_is_range_checked_on_the_loose_road() -> None:
    types = parse_types("CAV AV CAV CAV CAV HV CHV CAV CAV")[None]
    cfg = TopologyConfig(comm_range_m=61.3)
    mc = MetricConfig(20.5, profile=PROFILE)
    res = solve_oracle(types, cfg, mc)
    ref = solve_oracle(types, cfg, mc, spacing_m=loose_spacings(types, PROFILE.spacings(20.5)))
    assert np.array_equal(res.actions, ref.actions) and np.array_equal(res.reward, ref.reward)
    free = build_topology(types, None, cfg, spacing_m=mc.loose_spacing(types))
    assert not free.joined[0, 2]  # CAV AV [CAV]: 71 m apart on the loose road
