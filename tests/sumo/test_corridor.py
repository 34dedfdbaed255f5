"""A user's corridor the project has never bundled (tests/sumo/data/corridor, issue 28): four
single-lane edges (22-28 m/s), trucks on Krauss (HV and AV), sedans on IDM, robotaxis on CACC and
ACC, several vTypes per pattern, trips and a flow, vehicle-level platoonctl.type params, a TOML
type map.  The docs' path (docs/model.md, "Calibrate your own vehicles") end to end: calibrate,
validate, evaluate --mix-from and run --disturbance first."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _sumo_helpers import ROOT, cli

from platoonctl.core.profile import load_profile

pytestmark = pytest.mark.sumo
CORRIDOR = ROOT / "tests" / "sumo" / "data" / "corridor"
CFG = CORRIDOR / "corridor.sumocfg"
MAP = f"@{CORRIDOR / 'types.toml'}"


@pytest.fixture(scope="module")
def profile(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("corridor") / "corridor.json"
    assert cli("calibrate", str(CFG), "--type-map", MAP, "--out", str(out)) == 0
    return out


def test_calibrate_krauss_trucks_and_a_grid_from_the_scenario(profile: Path) -> None:
    prof = load_profile(profile)
    # the grid's top: truck_h's maxSpeed (23), the lowest speed every vType keeps; half below
    assert prof.v_e[-1] == 23.0 and prof.v_e[0] == 11.5
    assert prof.step_length_s == pytest.approx(0.1)  # the scenario's step
    members = prof.source["members"]
    assert members["truck_h"]["pattern"] == "H" and members["truck_a"]["pattern"] == "A"
    # shares of the demand: 19 robotaxis as CAV (a flow of 12 + 7 trips), 1 robotaxi_xl
    assert members["robotaxi.PA"]["vehicles"] == pytest.approx(19.0)
    h = prof.point(5, 23.0)
    truck = next(m.point for m in h.mix if m.vtype == "truck_h")
    # at its desired speed the Krauss truck ignores the gap on one side: recorded, not refused
    free = [r for r in truck.regimes if "no gap response" in r.regime]
    assert free and all(r.f_s == 0.0 and np.isinf(r.lam) for r in free)
    assert np.isfinite(truck.lam) and truck.gh.f_s > 0
    # a pattern of several vTypes: the share-weighted mean of its members' lambda
    pt = prof.point(5, 20.0)
    assert pt.lam == pytest.approx(sum(m.weight * m.point.lam for m in pt.mix))
    assert len(pt.mix) == 6


def test_calibrate_above_a_desired_speed_names_the_way_out(tmp_path: Path, capsys) -> None:
    assert cli("calibrate", str(CFG), "--type-map", MAP, "--v-e", "24",
               "--out", str(tmp_path / "p.json")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "truck_h" in err
    assert "--v-e up to 23" in err and "--exclude truck_h" in err


def test_validate_every_member_and_the_mix(profile: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "v"
    assert cli("experiment", "validate", "--scenario", str(CFG), "--type-map", MAP,
               "--model", str(profile), "--dynamics", "sumo", "--patterns", "PA,H",
               "--followers", "4", "--out", str(out), "--no-progress",
               # (c)-(e): two short runs of the corridor's own traffic
               "--strategies", "ps2,none", "--replications", "1", "--warmup", "200",
               "--end", "230") == 0
    text = capsys.readouterr()
    # a note: on stdout (docs/errors.md)
    assert "in its demand shares (CAV 0.385, CHV 0.096, AV 0.154, HV 0.365)" in text.out
    import pandas as pd

    runs = pd.read_csv(out / "orders_runs.csv")
    assert set(runs["drivers"]) == {"own"} and np.allclose(runs["p_cav"], 0.3846)
    # the settled flow of the corridor's vTypes beside the profile's capacity (the string's
    # tail still closes up after 200 s: a few %, not the bundled traffic's 2509-2680 veh/h)
    assert (runs["capacity_error"].abs() < 0.05).all(), runs["capacity_error"].tolist()

    summ = pd.read_csv(out / "summary.csv")
    sp = pd.read_csv(out / "spacing.csv")
    assert set(sp["vtype"]) == {"robotaxi.PA", "robotaxi_xl.PA", "sedan.H", "sedan_c.H",
                                "wagon_c.H", "sedan", "sedan_old", "truck_h"}
    assert (sp["rel_error"].abs() <= 0.01).all()  # spacing within 1 % per member vType
    pats = summ[summ["pattern_row"]]
    assert sorted(pats["pattern"]) == ["H", "PA"] and pats["vtype"].str.startswith("mix").all()
    assert pats["verdict_agrees"].all()
    assert (summ["gain_diff"].abs() <= 0.005).all()


def test_evaluate_at_the_scenarios_own_mix_and_speed(profile: Path, capsys) -> None:
    assert cli("evaluate", "--policy", "drl", "--model", str(profile), "--mix-from", str(CFG),
               "--type-map", MAP, "--seeds", "4", "--selection-seeds", "2", "--no-oracle") == 0
    out = capsys.readouterr().out
    # 52 vehicles: CAV 20 (19 robotaxis + 1 xl), CHV 5, AV 8, HV 19; trucks set the speed
    assert "CAV 0.385, CHV 0.096, AV 0.154, HV 0.365" in out
    assert "v_e = 22.64 m/s" in out


def test_disturbance_first_picks_a_vehicle_that_stays(tmp_path: Path, capsys) -> None:
    args = ("run", str(CFG), "--type-map", MAP, "--disturbance", "first", "--no-progress",
            "--fcd-period", "0", "--end", "300")
    assert cli(*args, "--disturbance-start", "150", "--out", str(tmp_path / "r")) == 0
    d = json.loads((tmp_path / "r" / "summary.json").read_text())["disturbance"]
    assert d["ran"] and d["vehicle"] != "t000" and "passed over taxis.0" in d["chosen"]
    assert d["vehicle_left_s"] is None or d["vehicle_left_s"] - 150 >= 126
    capsys.readouterr()
    # at 290 s every vehicle on the road leaves within 120 s: the front-most that stays the dip
    # and the recovery hold, its recovery window cut (stated); at 355 s (the road empties at 364 s) none stays that long
    assert cli(*args, "--end", "420", "--disturbance-start", "290",
               "--out", str(tmp_path / "r2")) == 0
    d = json.loads((tmp_path / "r2" / "summary.json").read_text())["disturbance"]
    assert "stays the dip and the recovery hold" in d["chosen"] and "cut" in d["chosen"]
    capsys.readouterr()
    assert cli(*args, "--end", "420", "--disturbance-start", "355",
               "--out", str(tmp_path / "r3")) == 2
    err = capsys.readouterr().err
    assert "stays for the dip and the recovery hold" in err and "--disturbance-start" in err


def test_generalization_at_the_scenarios_own_mix(profile: Path, tmp_path: Path,
                                                 capsys) -> None:
    import pandas as pd

    out = tmp_path / "g"
    assert cli("experiment", "generalization", "--model", str(profile), "--mix-from", str(CFG),
               "--type-map", MAP, "--trials", "4", "--n", "100", "--chunk", "2",
               "--policies", "ps2,ps1", "--out", str(out), "--no-progress") == 0
    assert "v_e 22.64 m/s" in capsys.readouterr().out
    trials = pd.read_csv(out / "generalization" / "trials.csv")
    assert np.allclose(trials["p_cav"], 0.3846)
    conf = json.loads((out / "generalization" / "summary.json").read_text())["config"]
    assert conf["v_e"] == 22.64 and conf["mix"] == pytest.approx([0.3846, 0.0962, 0.1538,
                                                                  0.3654])
