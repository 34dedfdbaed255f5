"""The reward measured in SUMO beside the profile's prediction (dist_reward), on synthetic
replicate data: the hand computation, the paired CI, PS2's exact zero, the marking rule and
the predicted reward as the core's reward_terms."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from platoonctl.core import sample_types
from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    reward_terms,
    sequence_metrics,
)
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology
from platoonctl.experiments import dist_reward as R
from platoonctl.experiments import stats
from platoonctl.experiments.common import find_policy, model_profile

CELL = ("p_cav",)


def _reps(seed: int = 0, n: int = 4, strategies=("ps2", "ps1", "x"), pens=(0.1, 0.4)):
    """Per-replication rows with random flows and SDs (the flow and SD keys of the disturbance
    tables)."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in pens:
        for s in strategies:
            for r in range(n):
                rows.append({"p_cav": p, "strategy": s, "rep": r,
                             "settled_flow_veh_h": float(rng.uniform(1500, 2500)),
                             "speed_sd_int_x": float(rng.uniform(5, 50)),
                             "reward_predicted": float(rng.normal())})
    return rows


def _by(rows, **kw):
    return [r for r in rows if all(r[k] == v for k, v in kw.items())]


def test_measured_reward_is_the_hand_computation(tmp_path):
    rows = _reps()
    assert R.add_measured(rows, CELL, flow="settled_flow_veh_h", sd="speed_sd_int_x")
    cells = R.cell_rows(rows, CELL, ("ps2", "ps1", "x"))
    # through a CSV, as the tables are read
    R_csv = tmp_path / "reward.csv"
    pd.DataFrame(cells).to_csv(R_csv, index=False)
    tab = pd.read_csv(R_csv)
    w = RewardConfig()
    for p in (0.1, 0.4):
        base = {r["rep"]: r for r in _by(rows, p_cav=p, strategy="ps2")}
        for s in ("ps1", "x"):
            hand = []
            for r in sorted(_by(rows, p_cav=p, strategy=s), key=lambda r: r["rep"]):
                b = base[r["rep"]]
                df = 100 * (r["settled_flow_veh_h"] - b["settled_flow_veh_h"]) / b["settled_flow_veh_h"]
                ds = 100 * (r["speed_sd_int_x"] - b["speed_sd_int_x"]) / b["speed_sd_int_x"]
                m = w.w_capacity * df - w.w_stability * ds
                assert (r["d_flow_pct"], r["d_sd_pct"]) == pytest.approx((df, ds), rel=1e-12)
                assert r["reward_measured"] == pytest.approx(m, rel=1e-12)
                hand.append(m)
            row = tab[(tab["p_cav"] == p) & (tab["strategy"] == s)].iloc[0]
            n = len(hand)
            half = 3.182446305284263 * np.std(hand, ddof=1) / math.sqrt(n)  # t_{3, 0.975}
            assert row["replications"] == n
            assert row["reward_measured.mean"] == pytest.approx(np.mean(hand), rel=1e-12)
            assert (row["reward_measured.lo"], row["reward_measured.hi"]) == pytest.approx(
                (np.mean(hand) - half, np.mean(hand) + half), rel=1e-9)
            t = np.mean(hand) / (np.std(hand, ddof=1) / math.sqrt(n))
            assert row["reward_measured.p"] == pytest.approx(2 * (1 - stats.t_cdf(abs(t), 3)))
            # the predicted reward: the mean over the same replications
            pred = np.mean([r["reward_predicted"] for r in _by(rows, p_cav=p, strategy=s)])
            assert row["reward_predicted"] == pytest.approx(pred)
            assert row["ratio"] == pytest.approx(pred / np.mean(hand))


def test_the_ci_is_paired_by_replication():
    """Replications differ tenfold, the strategy is +4 % flow and -2 % SD on every one: the
    paired CI is a point (an unpaired one would span the replications' spread)."""
    rows = []
    for r, (f, sd) in enumerate([(500.0, 5.0), (2000.0, 40.0), (5000.0, 90.0)]):
        rows.append({"p_cav": 0.2, "strategy": "ps2", "rep": r, "flow": f, "sd": sd})
        rows.append({"p_cav": 0.2, "strategy": "drl", "rep": r, "flow": f * 1.04, "sd": sd * 0.98})
    rows = rows[::-1]  # the order of the rows does not matter, the replication does
    R.add_measured(rows, CELL, flow="flow", sd="sd")
    (drl,) = [c for c in R.cell_rows(rows, CELL, ("drl",))]
    assert drl["reward_measured.mean"] == pytest.approx(0.5 * 4 + 0.5 * 2)
    assert drl["reward_measured.ci"] == pytest.approx(0.0, abs=1e-9)
    assert drl["d_flow_pct.mean"] == pytest.approx(4.0) and drl["d_sd_pct.mean"] == pytest.approx(-2.0)
    # a replication PS2 lacks is no pair: left out, not matched with another replication
    rows = [r for r in rows if not (r["strategy"] == "ps2" and r["rep"] == 1)]
    R.add_measured(rows, CELL, flow="flow", sd="sd")
    (drl,) = R.cell_rows(rows, CELL, ("drl",))
    assert drl["replications"] == 2 and drl["reward_measured.mean"] == pytest.approx(3.0)
    assert math.isnan(next(r for r in rows if r["strategy"] == "drl" and r["rep"] == 1)
                      ["reward_measured"])


def test_ps2_measured_and_predicted_reward_are_exactly_zero():
    rows = _reps()
    for r in rows:
        if r["strategy"] == "ps2":
            r["reward_predicted"] = 0.0
    R.add_measured(rows, CELL, flow="settled_flow_veh_h", sd="speed_sd_int_x")
    assert all(r["reward_measured"] == 0.0 for r in rows if r["strategy"] == "ps2")
    for c in R.cell_rows(rows, CELL, ("ps2",)):
        assert (c["reward_measured.mean"], c["reward_measured.ci"]) == (0.0, 0.0)
        assert c["verdict"] == "baseline" and not c["marked"] and not c["resolved"]
    prof = model_profile("sumo")
    types = sample_types(np.random.default_rng(1), 1, 100, (0.2, 0.2, 0.3, 0.3))[0]
    got = R.predicted_terms(types, "ps2", None, MetricConfig(20.0, profile=prof))
    assert got["reward_predicted"] == 0.0 and got["reward_predicted_full"] == 0.0


def test_no_ps2_no_measured_reward():
    rows = [r for r in _reps() if r["strategy"] != "ps2"]
    assert not R.add_measured(rows, CELL, flow="settled_flow_veh_h", sd="speed_sd_int_x")
    assert "reward_measured" not in rows[0]
    note = R.no_baseline_note(("ps1", "drl"))
    assert note is not None and "PS2 is not in the grid" in note
    assert R.no_baseline_note(("ps1", "ps2")) is None
    md = R.markdown([], CELL, "t", "ctx", note)
    assert "PS2 is not in the grid" in md


def _ci(mean, lo, hi, n=3):
    return stats.CI(mean, lo, hi, float("nan"), n)


@pytest.mark.parametrize(("pred", "ci", "verdict"), [
    (2.0, _ci(2, 1, 3), "agrees"),
    (4.0, _ci(2, 1, 3), "agrees"),  # ratio 2: the band is closed
    (1.0, _ci(2, 1, 3), "agrees"),  # ratio 0.5
    (4.01, _ci(2, 1, 3), "magnitude"),
    (0.99, _ci(2, 1, 3), "magnitude"),
    (-1.0, _ci(2, 1, 3), "sign"),
    (0.0, _ci(2, 1, 3), "sign"),  # a prediction of exactly 0 has no sign
    (-2.0, _ci(-2, -3, -1), "agrees"),
    (-5.0, _ci(-2, -3, -1), "magnitude"),
    (1.0, _ci(-2, -3, -1), "sign"),
    (9.0, _ci(1, -1, 3), "unresolved"),  # CI straddles 0
    (-9.0, _ci(1, 0, 2), "unresolved"),  # CI touches 0: does not exclude it
    (-9.0, _ci(2, float("nan"), float("nan"), 1), "unresolved"),  # one replication
    (float("nan"), _ci(2, 1, 3), "no prediction"),
])
def test_mark(pred, ci, verdict):
    assert R.mark(pred, ci) == verdict
    assert (verdict in R.MARKED) == (verdict in ("sign", "magnitude"))


def test_cell_rows_mark_column():
    rows = []
    for r, (f, sd) in enumerate([(2000.0, 10.0), (2100.0, 11.0), (1900.0, 12.0)]):
        rows.append({"p_cav": 0.1, "strategy": "ps2", "rep": r, "flow": f, "sd": sd,
                     "reward_predicted": 0.0})
        rows.append({"p_cav": 0.1, "strategy": "a", "rep": r, "flow": f * (1.02 + 0.001 * r),
                     "sd": sd, "reward_predicted": -1.0})
        rows.append({"p_cav": 0.1, "strategy": "b", "rep": r, "flow": f * (1.02 + 0.001 * r),
                     "sd": sd, "reward_predicted": 1.2})
    R.add_measured(rows, CELL, flow="flow", sd="sd")
    out = {c["strategy"]: c for c in R.cell_rows(rows, CELL, ("ps2", "a", "b"))}
    assert out["a"]["resolved"] and out["a"]["verdict"] == "sign" and out["a"]["marked"]
    assert out["b"]["verdict"] == "agrees" and not out["b"]["marked"]
    md = R.markdown(list(out.values()), CELL, "t", "ctx")
    assert "**sign**" in md and "| P_CAV |" in md and "2 measured rewards resolved" in md


@pytest.mark.parametrize("model", ["paper", "sumo"])
def test_predicted_reward_is_reward_terms_of_the_strategy_topology(model):
    prof = model_profile(model)
    mc = MetricConfig(20.5, profile=prof)
    rc = RewardConfig()
    types = sample_types(np.random.default_rng(7), 1, 100, (0.3, 0.1, 0.3, 0.3))[0]
    t = types[None]
    # the topology the controller forms at equilibrium: the road before any platoon forms
    # under a calibrated profile (None = the analytic range check under the paper's model)
    sp = mc.loose_spacing(t)
    base = sequence_metrics(build_topology(t, None, TopologyConfig(Scheme.PS2), v_e=20.5,
                                           spacing_m=sp), mc)
    pfile = find_policy("drl", model)
    from platoonctl.experiments.bridge import _drl_rollout

    topos = {"ps1": build_topology(t, None, TopologyConfig(Scheme.PS1), v_e=20.5, spacing_m=sp),
             "none": build_topology(t, np.zeros_like(t), TopologyConfig(), v_e=20.5,
                                    spacing_m=sp)}
    if pfile is not None:
        topos["drl"] = _drl_rollout(t, pfile, TopologyConfig(), 20.5, mc.calibrated)[0]
    for s, topo in topos.items():
        m = sequence_metrics(topo, mc)
        want = reward_terms(m.capacity, m.gh, base.capacity, base.gh, rc,
                            scale=mc.stability_scale(base.gh))
        got = R.predicted_terms(types, s, str(pfile) if pfile else None, mc, rc)
        assert got["reward_predicted_full"] == float(want.reward[0])
        assert got["r_capacity_predicted"] == float(want.r_capacity[0])
        assert got["r_stability_predicted"] == float(want.r_stability[0])
        assert got["r_penalty_predicted"] == float(want.r_penalty[0])
        # the compared number: the same terms without the capacity penalty
        assert got["reward_predicted"] == pytest.approx(
            rc.w_capacity * want.r_capacity[0] + rc.w_stability * want.r_stability[0], rel=1e-12)
    # a strategy without an analytic counterpart: no prediction, not a wrong one
    got = R.predicted_terms(types, "someday", None, mc, rc)
    assert all(math.isnan(v) for v in got.values())
