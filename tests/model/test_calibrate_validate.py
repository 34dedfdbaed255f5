"""calibrate (libsumo getFollowSpeed) and a small experiment validate, on real SUMO."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from platoonctl.core.profile import load_profile, resolve_profile
from tests.contract._contract import cli, one_error_line

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.sumo


def test_calibrate_default_reproduces_the_builtin_sumo_profile(tmp_path, capsys):
    out = tmp_path / "sumo.json"
    # the built-in's grid (14-26 m/s); without --v-e the grid comes from the scenario
    assert cli("calibrate", ROOT / "sumo_scenarios" / "default", "--name", "sumo",
               "--v-e", "14:26:0.25", "--out", out) == 0
    assert "wrote" in capsys.readouterr().out
    assert load_profile(out).hash == resolve_profile("sumo").hash


def test_calibrate_a_user_scenario_with_a_type_map(tmp_path):
    out = tmp_path / "fm.json"
    fm = ROOT / "sumo_scenarios" / "flows_mixed"
    assert cli("calibrate", fm, "--type-map", f"@{fm / 'types.toml'}", "--v-e", "16:21:1",
               "--out", out) == 0
    prof = load_profile(out)
    assert prof.v_e == (16.0, 17.0, 18.0, 19.0, 20.0, 21.0)
    assert prof.step_length_s == pytest.approx(0.1)
    assert set(prof.source["members"])  # the probed vTypes are recorded


@pytest.mark.parametrize(("argv", "match"), [
    (["sumo_scenarios/flows_mixed"], "without a platoonctl type"),
    (["sumo_scenarios/default", "--v-e", "40"], "no equilibrium at v_e 40"),
    (["sumo_scenarios/nothere"], "not found"),
    (["sumo_scenarios/default", "--exclude", "bogus"], "unknown vType 'bogus'"),
])
def test_calibrate_bad_input_one_line_exit_2(tmp_path, capsys, argv, match):
    argv = [str(ROOT / argv[0]), *argv[1:]]
    assert cli("calibrate", *argv, "--out", tmp_path / "p.json") == 2
    one_error_line(capsys.readouterr().err, match)
    assert not (tmp_path / "p.json").exists()


def test_small_validate_gain_matches_the_profile(tmp_path, capsys):
    """Two patterns, both dynamics, short strings: fails when the measured per-vehicle gain
    departs from the profile's |H| by more than the tolerance, or a verdict is wrong."""
    out = tmp_path / "val"
    assert cli("experiment", "validate", "--patterns", "PA,A", "--followers", "8",
               "--no-orders", "--out", out) == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    # sumo's A: both its vTypes (cav.A, av; one law in the profile); paper: the first one
    assert [(r["dynamics"], r["pattern"], r["vtype"]) for r in rows] == [
        ("paper", "PA", "cav.PA"), ("paper", "A", "cav.A"), ("sumo", "PA", "cav.PA"),
        ("sumo", "A", "cav.A"), ("sumo", "A", "av")]
    assert [r["pattern_row"] for r in rows] == ["True", "True", "True", "True", "False"]
    for r in rows:
        assert r["verdict_agrees"] == "True", r
        assert r["collision"] == "False", r
        if (r["dynamics"], r["pattern"]) != ("paper", "A"):  # paper's A: strongly unstable
            assert abs(float(r["gain_diff"])) <= 0.005, r
    sp = {(r["dynamics"], r["pattern"], r["vtype"]): float(r["rel_error"])
          for r in csv.DictReader((out / "spacing.csv").open())}
    assert all(abs(e) < 0.01 for e in sp.values()), sp
    assert (out / "gains_sumo.png").stat().st_size > 0
    conf = json.loads((out / "config.json").read_text())
    assert conf["profiles"]["sumo"]["hash"] == resolve_profile("sumo").hash
    assert "(a) per-vehicle gain" in (out / "validate.md").read_text()


@pytest.mark.slow
def test_tiny_strategy_grid_orders_and_throughput(tmp_path):
    """(c) and (d) on a tiny grid: PS1 vs PS2, one replication, 90 s runs."""
    out = tmp_path / "val"
    assert cli("experiment", "validate", "--patterns", "CA", "--followers", "4",
               "--strategies", "ps2,ps1", "--penetrations", "0.4", "--replications", "1",
               "--drivers", "paper", "--warmup", "60", "--end", "90", "--workers", "1",
               "--no-progress", "--out", out) == 0
    orders = list(csv.DictReader((out / "orders.csv").open()))
    assert {(o["dynamics"], o["p_cav"]) for o in orders} == {("paper", "0.4"), ("sumo", "0.4")}
    runs = list(csv.DictReader((out / "orders_runs.csv").open()))
    assert len(runs) == 4
    # the safety-flagged runs per cell (docs/metrics.md, Safety flags), from the runs' flags
    for o in orders:
        cell = [r for r in runs if (r["dynamics"], r["p_cav"]) == (o["dynamics"], o["p_cav"])]
        for s in ("ps2", "ps1"):
            assert int(o[f"safety_flagged_{s}"]) == sum(
                bool(r["safety_flags"]) for r in cell if r["strategy"] == s)
    for r in runs:  # the settled string carries about the profile's capacity
        assert abs(float(r["capacity_error"])) < 0.1, r
    assert not list((out / "orders").glob("drivers_*/disturbance/runs/*"))  # tables only
    md = (out / "validate.md").read_text()
    assert "(d) strategy order" in md and "(e) the reward measured in SUMO" in md
    # a tau with no value says why (a constant column, a NaN), in orders.csv and the table
    for o in orders:
        for k in ("tau_gh_sd", "tau_gh_amp"):
            assert (o[k] in ("", "nan")) == bool(o[f"{k}_undefined"]), o
    assert "+nan" not in md and "tau (SD)" in md, [ln for ln in md.splitlines() if "nan |" in ln]
    # (e): per run the measured reward vs PS2 of its cell; one replication: unresolved
    for r in runs:
        b = next(x for x in runs if x["strategy"] == "ps2" and x["dynamics"] == r["dynamics"])
        df = 100 * (float(r["flow_measured"]) / float(b["flow_measured"]) - 1)
        ds = 100 * (float(r["speed_sd_int_x"]) / float(b["speed_sd_int_x"]) - 1)
        assert float(r["reward_measured"]) == pytest.approx(0.5 * df - 0.5 * ds, abs=1e-9)
    rew = list(csv.DictReader((out / "reward.csv").open()))
    assert {(r["dynamics"], r["strategy"]) for r in rew} == {
        (d, s) for d in ("paper", "sumo") for s in ("ps2", "ps1")}
    for r in rew:
        assert r["verdict"] == ("baseline" if r["strategy"] == "ps2" else "unresolved")
        if r["strategy"] == "ps2":
            assert float(r["reward_measured.mean"]) == 0.0 == float(r["reward_predicted"])


def test_calibrate_keeps_an_existing_profile_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "p.json"
    out.write_text("{}")
    assert cli("calibrate", ROOT / "sumo_scenarios" / "tiny", "--v-e", "20", "--out", out) == 2
    one_error_line(capsys.readouterr().err, "exists")
    assert out.read_text() == "{}"
    assert cli("calibrate", ROOT / "sumo_scenarios" / "tiny", "--v-e", "20", "--out", out,
               "--overwrite") == 0
    assert load_profile(out).v_e == (20.0,)
