"""``platoonctl run --policy oracle`` with real libsumo: it runs, forms platoons without
collisions, re-solves only when its inputs change, records what it optimised, and its decision
in a round is ``solve_oracle``'s on that round's measured sequence."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import TINY, cli
from _sumo_helpers import run_fails as _fails

from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.profile import resolve_profile
from platoonctl.core.topology import Scheme, build_topology
from platoonctl.sumo.controller import ControllerConfig, Dynamics, spacing_front_to_front

pytestmark = pytest.mark.sumo


def profile_grid_snap(profile, v: float) -> float:
    from platoonctl.policy.oracle import OracleVe

    return OracleVe(tuple(profile.v_e)).snap(v)


def test_run_oracle_on_tiny(tmp_path: Path, capsys) -> None:
    out = tmp_path / "oracle"
    assert cli("run", str(TINY), "--policy", "oracle", "--out", str(out), "--no-progress",
               "--fcd-period", "0") == 0
    assert "policy=oracle" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is True and s["policy"] == "oracle" and s["policy_used"] is None
    assert s["collisions"]["count"] == 0 and s["emergency_brakings"]["count"] == 0
    assert s["platoons"]["max_size"] >= 2
    assert pd.read_parquet(out / "timeseries.parquet")["platoon_max_size"].max() >= 2
    o = s["oracle"]
    assert o["centralised"] is True and o["model_profile"]["name"] == "sumo"
    assert o["model_profile"]["hash"] == resolve_profile("sumo").hash
    assert "front vehicle" in o["v_e_rule"] and o["profile_dynamics"] == "sumo"
    # re-solved only when the inputs changed: a handful of solves in 600 rounds
    c = s["control"]
    assert c["rounds"] == 600 and 1 <= o["solves"] <= 30 and c["policy_calls"] == o["solves"]
    assert o["solves"] + o["rounds_reused"] == c["rounds"]
    assert sum(o["rounds_by_v_e"].values()) == c["rounds"]
    assert all(14.0 <= float(v) <= 26.0 for v in o["rounds_by_v_e"])
    assert json.loads((out / "config.json").read_text())["run"]["model"] is None


def test_run_oracle_under_the_paper_dynamics_uses_the_paper_model(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    assert cli("run", str(TINY), "--policy", "oracle", "--dynamics", "paper", "--end", "30",
               "--out", str(out), "--no-progress", "--fcd-period", "0") == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["collisions"]["count"] == 0 and s["platoons"]["max_size"] >= 2
    assert s["oracle"]["model_profile"]["given"] == "paper"
    assert s["oracle"]["model_profile"]["analytic"] is True
    assert not [w for w in s["warnings"] if "policy oracle" in w]
    # --model of the other family: it runs, with a warning saying so
    out2 = tmp_path / "paper_sumo_model"
    assert cli("run", str(TINY), "--policy", "oracle", "--dynamics", "paper", "--model", "sumo",
               "--end", "5", "--out", str(out2), "--no-progress", "--fcd-period", "0") == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    assert s2["oracle"]["model_profile"]["name"] == "sumo"
    assert [w for w in s2["warnings"] if "policy oracle" in w and "sumo dynamics" in w]


@pytest.mark.parametrize("dynamics", ["sumo", "paper"])
def test_the_oracle_round_is_solve_oracle_on_the_measured_sequence(tmp_path: Path,
                                                                   dynamics: str) -> None:
    """At every 50th round of a run (range 80 m: some range checks fail), the controller's
    topology is the one ``solve_oracle`` gives for that round's types, measured spacings and
    v_e, under the dynamics' profile; and it is not PS2's."""
    import libsumo

    from platoonctl.sumo.adapter import ListenerAdapter
    from platoonctl.sumo.plugin import prepare

    plugin = prepare(TINY, tmp_path / "work")
    libsumo.start(["sumo", "-c", str(TINY / "scenario.sumocfg"), *plugin.sumo_args,
                   "--no-step-log"])
    seen_out_of_range = differs_from_ps2 = False
    checked = 0
    profile = resolve_profile("paper" if dynamics == "paper" else "sumo")
    try:
        ctrl = plugin.controller("oracle", ControllerConfig(dynamics=Dynamics(dynamics),
                                                            comm_range_m=80.0))
        lid = libsumo.addStepListener(ListenerAdapter(ctrl))
        for k in range(1, 401):
            libsumo.simulationStep()
            if k % 50:
                continue
            state = ctrl.adapter.read_state(ctrl.ids, with_accel=False)
            assert state.ids == ctrl.ids  # the order the round decided on
            spacing = spacing_front_to_front(state.pos)
            v_e = ctrl.oracle_v_e
            assert v_e in profile.v_e
            # the told v_e: the front vehicle's speed on the grid, or one it held earlier
            assert v_e == profile_grid_snap(profile, float(state.speed[0])) or \
                ctrl._speed_state.held_rounds > 0
            want = solve_oracle(ctrl.types, ctrl.topo_cfg, MetricConfig(v_e, profile=profile),
                                spacing_m=spacing)
            topo = build_topology(ctrl.types, want.actions, ctrl.topo_cfg, spacing_m=spacing)
            assert np.array_equal(ctrl.topology.pattern, topo.pattern), k
            assert np.array_equal(ctrl.topology.platoon_id, topo.platoon_id), k
            ps2_cfg = replace(ctrl.topo_cfg, scheme=Scheme.PS2)
            ps2 = build_topology(ctrl.types, None, ps2_cfg, spacing_m=spacing)
            unlimited = build_topology(ctrl.types, None, replace(ps2_cfg, comm_range_m=1e9),
                                       spacing_m=spacing)
            seen_out_of_range |= bool((ps2.joined != unlimited.joined).any())
            differs_from_ps2 |= not np.array_equal(ps2.pattern, topo.pattern)
            checked += 1
        libsumo.removeStepListener(lid)
    finally:
        libsumo.close()
    assert checked == 8 and seen_out_of_range
    if dynamics == "sumo":  # under SUMO's calibrated laws PS2 is not optimal on this sequence
        assert differs_from_ps2
    assert ctrl.n_policy_calls < 20  # solves, of 400 rounds


def test_bad_oracle_options_are_one_line_errors(tmp_path: Path, capsys,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # a default run directory would land here
    _fails(capsys, str(TINY), "--policy", "oracle", "--v2v-loss", "0.1",
           match="policy oracle: a centralised reference")
    _fails(capsys, str(TINY), "--policy", "ps2", "--model", "sumo",
           match="--model: only --policy oracle")
    _fails(capsys, str(TINY), "--policy", "oracle", "--model", str(tmp_path / "no.json"),
           match="no.json")
    assert not list(tmp_path.glob("runs/*"))  # refused before any run directory was made
