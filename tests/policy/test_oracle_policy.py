"""``--policy oracle``'s policy object (pure, no SUMO): how it resolves, the v_e rule it
decides at, and that its decision is ``solve_oracle``'s."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.topology import TopologyConfig
from platoonctl.errors import PolicyError
from platoonctl.policy.base import as_policy, oracle_warning, resolve_policy, trained_policy_path
from platoonctl.policy.oracle import OracleVe, SequenceOracle

GRID = tuple(float(v) for v in np.arange(14.0, 26.01, 0.25))


def test_the_oracle_resolves_to_the_profile_of_the_dynamics() -> None:
    sumo, paper = resolve_policy("oracle", "sumo"), resolve_policy("oracle", "paper")
    assert isinstance(sumo, SequenceOracle) and sumo.label == "oracle"
    assert sumo.profile.name == "sumo" and not sumo.profile.analytic
    assert paper.profile.analytic and paper.model_given == "paper"
    assert resolve_policy("oracle").profile.name == "sumo"  # run's default dynamics
    # --model wins over the dynamics, with a warning when it is of the other family
    other = resolve_policy("oracle", "paper", model="sumo")
    assert other.profile.name == "sumo"
    assert "sumo dynamics" in oracle_warning(other, "paper")
    assert oracle_warning(sumo, "sumo") is None and oracle_warning(paper, "paper") is None
    assert as_policy(sumo) is sumo  # no ForeignPolicy wrapper: the controller recognises it
    rec = sumo.record()
    assert rec["model_profile"]["hash"] == sumo.profile.hash and rec["centralised"] is True


def test_model_is_refused_for_every_other_policy() -> None:
    with pytest.raises(PolicyError, match="only --policy oracle"):
        resolve_policy("ps2", "sumo", model="sumo")


def test_the_oracle_is_no_trained_policy_and_reads_no_observations() -> None:
    with pytest.raises(PolicyError, match="not a trained policy"):
        trained_policy_path("oracle")
    with pytest.raises(PolicyError, match="whole lane sequence"):
        resolve_policy("oracle", "sumo").act(np.zeros((3, 11), dtype=np.float32))


def test_v_e_is_snapped_to_the_profile_grid_clipped_to_its_ends() -> None:
    rule = OracleVe(GRID)
    assert rule.snap(20.1) == 20.0 and rule.snap(20.2) == 20.25
    assert rule.snap(31.0) == 26.0 and rule.snap(3.0) == 14.0


def test_the_oracle_decides_as_solve_oracle_on_the_measured_spacings() -> None:
    rng = np.random.default_rng(5)
    topo = TopologyConfig(comm_range_m=90.0)
    for dyn in ("sumo", "paper"):
        pol = resolve_policy("oracle", dyn)
        for _ in range(20):
            n = int(rng.integers(2, 40))
            types = rng.integers(0, 4, n).astype(np.int8)
            spacing = rng.uniform(25.0, 60.0, n)
            v = float(rng.choice(GRID[20:36]))
            want = solve_oracle(types, topo, MetricConfig(v, profile=pol.profile),
                                spacing_m=spacing).actions
            assert np.array_equal(pol.actions(types, spacing, topo, v), want)
