"""A plain SUMO scenario (tests/sumo/data/own_flows: the author's own vType names, four
<flow>s, no platoonctl params) runs with --type-map; platoons form and dissolve as vehicles
enter and leave; every listed bad input is one line and exit 2."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import ROOT, cli
from _sumo_helpers import run_fails as _fails

pytestmark = pytest.mark.sumo
OWN = ROOT / "tests" / "sumo" / "data" / "own_flows"
MAP = "car=HV,acc_*=AV,cacc_car=CAV,conn_*=CHV"


def _run(tmp: Path, name: str, *extra: str, scenario: Path = OWN / "own.sumocfg") -> dict:
    out = tmp / name
    assert cli("run", str(scenario), "--out", str(out), "--no-progress", *extra) == 0
    return json.loads((out / "summary.json").read_text())


def _fcd_steps(path: Path) -> list[tuple[float, dict[str, dict[str, str]]]]:
    steps = []
    for m in re.finditer(r'<timestep time="([^"]+)">(.*?)</timestep>', path.read_text(), re.S):
        vehs = {}
        for v in re.finditer(r"<vehicle ([^>]*)/>", m.group(2)):
            a = dict(re.findall(r'([\w.]+)="([^"]*)"', v.group(1)))
            vehs[a["id"]] = a
        steps.append((float(m.group(1)), vehs))
    return steps


@pytest.mark.parametrize("policy", ["ps1", "ps2", "none", "drl"])
def test_policies_run_on_a_plain_scenario(tmp_path: Path, policy: str) -> None:
    s = _run(tmp_path, policy, "--type-map", MAP, "--policy", policy, "--fcd-period", "0")
    assert s["complete"] and s["collisions"]["count"] == 0
    assert s["types"]["car"] == {"type": "HV", "from": "--type-map 'car'",
                                 "carFollowModel": "Krauss"}
    assert s["types"]["cacc_car"]["type"] == "CAV"
    assert s["disturbance"]["ran"] is False and s["recovery"] is None
    assert s["vehicles"]["seen"] >= 15 and s["vehicles"]["network_emptied_s"] is not None
    assert s["end_reason"] == "network_empty" and s["sumo_seed"] == 23423
    if policy == "none":
        assert s["platoons"]["max_size"] == 0
    else:
        assert s["platoons"]["max_size"] >= 2
    # the user's files are untouched; the derived vTypes live in the run directory
    derived = (tmp_path / policy / "platoonctl.vtypes.add.xml").read_text()
    assert 'id="cacc_car.PA"' in derived and 'id="conn_car.PH"' in derived
    assert 'id="car.' not in derived and 'id="acc_car.' not in derived  # HV/AV untouched
    if policy == "ps2":  # the generated file passes SUMO's strict check with the scenario
        import subprocess

        from platoonctl.sumo.adapter import sumo_binary

        r = subprocess.run([sumo_binary(), "-c", str(OWN / "own.sumocfg"), "--additional-files",
                            str(tmp_path / policy / "platoonctl.vtypes.add.xml"), "-X", "always",
                            "--end", "0", "--no-step-log"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


def test_platoons_form_and_dissolve_as_vehicles_enter_and_leave(tmp_path: Path) -> None:
    _run(tmp_path, "r", "--type-map", MAP, "--policy", "ps2")
    out = tmp_path / "r"
    ts = pd.read_parquet(out / "timeseries.parquet")
    steps = _fcd_steps(out / "fcd.xml")
    first = set(steps[0][1])
    joined_late: set[str] = set()  # vehicles that entered after the start and joined
    platoons = []  # per step: platoon id (its leader) -> members
    prev: dict[str, dict[str, str]] = {}
    for _t, vehs in steps:
        groups: dict[str, set[str]] = {}
        for vid, a in vehs.items():
            # a platoon never contains a vehicle that is no longer in the simulation (the FCD
            # of a step is written before the controller re-plans after it: one step of lag)
            if a.get("platoon"):
                assert a["platoon"] in vehs or a["platoon"] in prev, (vid, a["platoon"])
                groups.setdefault(a["platoon"], set()).add(vid)
            # params are set right after the insertion step (the FCD of that step lacks them)
            assert a.get("platoonctl.type") in ("CAV", "CHV", "AV", "HV") or vid not in prev
            if vid not in first and int(a.get("z", "0")) >= 1:
                joined_late.add(vid)
            if a.get("platoonctl.type") in ("HV", "AV"):  # never switched: the user's vType
                assert a["type"] in ("car", "acc_car"), a
        platoons.append((set(vehs), groups))
        prev = vehs
    # a platoon dissolves because its leader left the road: it is gone two steps later
    dissolved = [p for k in range(len(platoons) - 2) for p in platoons[k][1]
                 if p not in platoons[k + 1][0] and p not in platoons[k + 2][1]]
    assert joined_late and dissolved
    n = ts["n_platoons"].to_numpy()
    k_max = int(np.argmax(n))
    assert n[k_max] >= 1 and n[-1] == 0 and ts["n_veh"].iloc[-1] == 0
    assert ts["n_veh"].max() > ts["n_veh"].iloc[0]  # vehicles entered over time
    spd = pd.read_parquet(out / "speeds.parquet")
    assert spd.shape[1] - 1 == json.loads((out / "summary.json").read_text())["n_vehicles"]
    assert spd.iloc[:, 1:].isna().any().all()  # each vehicle absent at some sample


def test_type_map_files_and_unmapped(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text('[type_map]\n"car" = "HV"\n"acc_*" = "AV"\n'
                                     '"cacc_car" = "CAV"\n"conn_*" = "CHV"\n')
    (tmp_path / "m.json").write_text(json.dumps(dict(p.split("=") for p in MAP.split(","))))
    a = _run(tmp_path, "toml", "--type-map", f"@{tmp_path / 'm.toml'}", "--end", "30")
    b = _run(tmp_path, "json", "--type-map", f"@{tmp_path / 'm.json'}", "--end", "30")
    assert {k: v["type"] for k, v in a["types"].items()} == \
        {k: v["type"] for k, v in b["types"].items()}
    c = _run(tmp_path, "unm", "--type-map", "cacc_car=CAV,nothing*=AV", "--unmapped", "HV",
             "--end", "30")
    assert c["types"]["car"]["type"] == "HV" and c["types"]["car"]["from"] == "--unmapped HV"
    assert any("nothing*" in w and "matches no vType" in w for w in c["warnings"])


def test_disturbance_first_on_a_plain_scenario(tmp_path: Path) -> None:
    s = _run(tmp_path, "d", "--type-map", MAP, "--disturbance", "first",
             "--disturbance-start", "30", "--disturbance-decel", "2", "--fcd-period", "0")
    d = s["disturbance"]
    # no vehicle of this short road stays the dip and 120 s of recovery (issue 28): the
    # front-most that stays the dip and the recovery hold, said in the summary
    assert d["ran"] and d["vehicle"] == "h.0" and d["start_s"] == 30
    assert d["chosen"].startswith("first: h.0") and "cut to its stay" in d["chosen"]
    assert s["peaks_after_disturbance"]["speed_sd"] > 0 and "recovery" in s
    assert s["collisions"]["count"] == 0


def _copy(tmp: Path) -> Path:
    dst = tmp / "sc"
    shutil.copytree(OWN, dst)
    return dst


def test_bad_inputs(tmp_path: Path, capsys) -> None:
    cfg = str(OWN / "own.sumocfg")
    _fails(capsys, cfg, match="vTypes without a platoonctl type: acc_car, cacc_car, car, conn_car")
    _fails(capsys, cfg, "--type-map", "car=XV", match="unknown type 'XV' for 'car'")
    _fails(capsys, cfg, "--type-map", "car", match="not VTYPE=TYPE")
    _fails(capsys, cfg, "--type-map", f"@{tmp_path / 'none.toml'}", match="cannot read")
    _fails(capsys, cfg, "--type-map", MAP, "--disturbance", "ghost", match="'ghost' never departs")
    _fails(capsys, cfg, "--unmapped", "CAV", match="invalid choice")
    sc = _copy(tmp_path)
    r = sc / "demand.rou.xml"
    r.write_text(r.read_text().replace('carFollowModel="CACC"', 'carFollowModel="Rail"'))
    _fails(capsys, str(sc / "own.sumocfg"), "--type-map", MAP,
           match="vType 'cacc_car': carFollowModel 'Rail' cannot be replaced")
    net = sc / "road.net.xml"
    text = net.read_text()
    lane = re.search(r'(<lane id="main_0"[^>]*/>)', text).group(1)
    net.write_text(text.replace(lane, lane + lane.replace("main_0", "main_1")))
    # a second lane is no longer bad input (issue 30): the road is a multi-lane corridor
    from platoonctl.sumo.inputs import read_scenario

    road = read_scenario(sc / "own.sumocfg").road
    assert road.multi_lane and road.main_lanes == 2
    assert r.read_text().count("<flow") == 4  # nothing of the user's was rewritten by us


def test_replay_colours_platoons_of_a_plain_scenario(tmp_path: Path) -> None:
    from platoonctl.replay.colours import FAMILIES, ROLES, assign_roles
    from platoonctl.replay.fcd import read_fcd

    _run(tmp_path, "r", "--type-map", MAP, "--policy", "ps2", "--end", "60")
    fcd = read_fcd(tmp_path / "r" / "fcd.xml")
    roles = assign_roles(fcd)
    fam = {FAMILIES[f] for f in roles.family.tolist()}
    assert fam <= {"cav", "chv", "av", "hv"} and {"cav", "chv"} <= fam  # no "other"
    cav = roles.family == FAMILIES.index("cav")
    for r in ("lead", "member"):
        assert (roles.role[cav] == ROLES.index(r)).any() or \
            (roles.role == ROLES.index(r)).any()
    assert (roles.role == ROLES.index("member")).any() and roles.from_params.mean() > 0.5


def test_metrics_of_a_changing_vehicle_set() -> None:
    """Aggregates are over the vehicles present; an empty sample has none (pure)."""
    from platoonctl.sumo.recorder import TS_COLUMNS, chunk_metrics

    nan = np.nan
    P = np.array([[100.0, 50.0, nan], [nan, nan, nan], [nan, 70.0, 40.0]])
    V = np.array([[20.0, 22.0, nan], [nan, nan, nan], [nan, 20.0, 24.0]])
    out = chunk_metrics(np.arange(3.0), P, V, np.zeros_like(P), np.zeros((3, 3)), 20.0,
                        np.array([5.0, 4.0, 4.5]))
    col = {c: out[:, k] for k, c in enumerate(TS_COLUMNS)}
    np.testing.assert_array_equal(col["n_veh"], [2, 0, 2])
    assert np.isnan(col["speed_mean"][1]) and np.isnan(col["fuel_mL_s_mean"][1])
    np.testing.assert_allclose(col["speed_mean"][[0, 2]], [21.0, 22.0])
    np.testing.assert_allclose(col["gap_min"][[0, 2]], [45.0, 26.0])  # leader's length


def test_multi_edge_route_is_one_road(tmp_path: Path) -> None:
    """Three single-lane edges with junctions: positions are distances along the route,
    continuous across the junctions, and the order (gaps) stays right on every edge."""
    s = _run(tmp_path, "me", "--end", "150", "--fcd-period", "0",
             scenario=ROOT / "sumo_scenarios" / "multi_edge")
    assert s["collisions"]["count"] == 0 and s["platoons"]["max_size"] >= 2
    pos = pd.read_parquet(tmp_path / "me" / "positions.parquet").iloc[:, 1:].to_numpy()
    assert np.nanmax(pos) > 3000  # on e3
    step = np.diff(pos, axis=0)
    assert np.nanmin(step) >= -1e-3 and np.nanmax(step) < 4.0  # no jumps (<= 40 m/s)
    ts = pd.read_parquet(tmp_path / "me" / "timeseries.parquet")
    assert ts["gap_min"].min() > 0
    cfg = json.loads((tmp_path / "me" / "config.json").read_text())
    assert cfg["resolved"]["road"]["edges"] == ["e1", "e2", "e3"]


def test_plugin_example_runs_in_its_own_libsumo_loop(tmp_path: Path) -> None:
    """docs/examples/own_loop.py, executed as the user would (a separate process)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(ROOT / "docs" / "examples" / "own_loop.py"),
                        str(OWN / "own.sumocfg"), MAP, str(tmp_path / "work")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    m = re.search(r"control rounds=(\d+)\s+largest platoon=(\d+)", r.stdout)
    assert m and int(m.group(1)) > 100 and int(m.group(2)) >= 2, r.stdout
    assert (tmp_path / "work" / "platoonctl.vtypes.add.xml").is_file()


def test_run_whose_vehicles_all_leave_before_end(tmp_path: Path) -> None:
    """tiny's 25 km road is empty after ~1243 s: the run stops there and says so, and the
    disturbance peaks are not polluted by the road's end (vehicles speeding up once the
    vehicles ahead left)."""
    from _sumo_helpers import TINY

    short = _run(tmp_path, "short", "--end", "60", "--fcd-period", "0", "--sample-interval",
                 "0.5", scenario=TINY)
    s = _run(tmp_path, "long", "--end", "1500", "--fcd-period", "0", "--sample-interval",
             "0.5", scenario=TINY)
    v = s["vehicles"]
    assert s["complete"] and s["end_reason"] == "network_empty"
    assert v["network_emptied_s"] == s["simulated_until_s"] < 1500 and v["seen"] == 10
    assert s["disturbance"]["vehicle_left_s"] == v["first_arrival_s"]  # the leader left first
    assert s["peaks_after_disturbance"]["fuel_mL_s_mean"] == pytest.approx(
        short["peaks_after_disturbance"]["fuel_mL_s_mean"])
    assert s["recovery"]["time_s"] == short["recovery"]["time_s"]
    assert s["peaks_whole_run"]["fuel_mL_s_mean"] > 2 * s["peaks_after_disturbance"][
        "fuel_mL_s_mean"]  # the road's end, reported only in the whole-run peaks


def test_sumo_seed_changes_a_run_with_human_randomness(tmp_path: Path) -> None:
    a = _run(tmp_path, "s1", "--type-map", MAP, "--seed", "1", "--fcd-period", "0")
    b = _run(tmp_path, "s2", "--type-map", MAP, "--seed", "2", "--fcd-period", "0")
    assert (a["sumo_seed"], b["sumo_seed"]) == (1, 2)
    assert a["energy"]["fuel_total_mL"] != b["energy"]["fuel_total_mL"]


def test_disturbance_vehicle_that_never_departs(tmp_path: Path, capsys) -> None:
    # h.99 could be made by flow h, but the flow makes only a few vehicles (the default start,
    # 600 s, lies after --end: an explicit --disturbance-start >= end is refused up front)
    _fails(capsys, str(OWN / "own.sumocfg"), "--type-map", MAP, "--disturbance", "h.99",
           "--end", "100", "--out", str(tmp_path / "a"),
           match="'h.99' never departed before the run's end")
    s = json.loads((tmp_path / "a.partial" / "summary.json").read_text())  # failed: kept as .partial
    assert s["complete"] is False and "never departed" in s["error"]
    _fails(capsys, str(OWN / "own.sumocfg"), "--type-map", MAP, "--disturbance", "h.99",
           "--disturbance-start", "20", "--out", str(tmp_path / "b"),
           match="'h.99' is not on the road at the disturbance start")


def test_make_scenario_finds_netconvert_without_path(tmp_path: Path, monkeypatch) -> None:
    from platoonctl.sumo.scenario import ScenarioSpec, netconvert_binary, write_scenario

    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    assert Path(netconvert_binary()).is_file()
    cfg = write_scenario(tmp_path, ScenarioSpec(n_vehicles=3, end_s=10, road_length_m=25000.0))
    assert (cfg.parent / "net.net.xml").is_file()


def test_fleet_from_bulk_lists() -> None:
    from platoonctl.sumo.controller import Fleet

    f = Fleet()
    assert not f.update((), ())
    assert f.update(("a", "b"), ()) and f.ids == ["a", "b"] and f.first == "a"
    before = f.ids
    assert f.update(("c", "d"), ("a", "d")) and f.ids == ["b", "c"]  # d: in and out at once
    assert f.ids is not before and f.n_seen == 4
